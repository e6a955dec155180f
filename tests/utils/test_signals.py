"""SIGTERM as Ctrl-C, and signals held while a step that cannot stop half-way runs."""

from __future__ import annotations

import os
import signal

import pytest

from orl_cli.errors import Terminated
from orl_cli.utils.signals import signals_deferred, sigterm_raises


def _send(sig) -> None:
    os.kill(os.getpid(), sig)  # the handler runs in this (the main) thread before kill returns


def test_a_signal_in_the_block_takes_effect_as_it_ends():
    steps = []
    with pytest.raises(KeyboardInterrupt):
        with signals_deferred():
            _send(signal.SIGINT)
            steps.append("after the signal")
    assert steps == ["after the signal"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_held_sigterm_goes_to_the_handler_before():
    with sigterm_raises():
        raises = signal.getsignal(signal.SIGTERM)
        with pytest.raises(Terminated), signals_deferred():
            _send(signal.SIGTERM)
        assert signal.getsignal(signal.SIGTERM) is raises


def test_a_held_signal_also_ends_a_block_that_raises():
    with pytest.raises(KeyboardInterrupt) as info, signals_deferred():
        _send(signal.SIGINT)
        raise ValueError("the cluster did not start")
    assert isinstance(info.value.__context__, ValueError)


def test_a_second_signal_takes_effect_at_once():
    steps = []
    with pytest.raises(KeyboardInterrupt), signals_deferred():
        _send(signal.SIGINT)
        steps.append("held")
        _send(signal.SIGINT)
        steps.append("not reached")
    assert steps == ["held"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_no_signal_no_effect():
    with signals_deferred():
        pass
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
