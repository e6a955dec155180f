"""SIGTERM as Ctrl-C: the one place a command or a sweep turns the signal into an exception."""

from __future__ import annotations

import contextlib
import signal
import threading

from orl_cli.errors import Terminated


@contextlib.contextmanager
def sigterm_raises():
    """Within the block, SIGTERM raises ``Terminated`` (a KeyboardInterrupt) in the main
    thread (the one Python delivers signals to), so the work unwinds as on Ctrl-C: temporary
    files are removed and a sweep stops its workers; the previous handler comes back after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Terminated()

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@contextlib.contextmanager
def signals_deferred(*signums: int):
    """Within the block, a first SIGINT or SIGTERM (or ``signums``) is held: it takes effect as
    the block ends, through whatever handler was there before (Ctrl-C's KeyboardInterrupt,
    ``sigterm_raises``' Terminated), also if the block raises. For a step that cannot be
    interrupted cleanly half-way, such as a dask local cluster starting (issue 22). A second
    signal within the block takes effect at once: a user who asks again is not kept waiting.
    Outside Python's main thread (which alone may set handlers) the block runs as it is."""
    signums = signums or (signal.SIGINT, signal.SIGTERM)
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []

    def restore() -> None:
        for s, handler in previous.items():
            signal.signal(s, handler)

    def hold(signum, frame):
        held.append(signum)
        if len(held) > 1:  # asked again: now
            restore()
            held.clear()
            signal.raise_signal(signum)

    previous = {s: signal.signal(s, hold) for s in signums}
    try:
        yield
    finally:
        restore()
        if held:
            signal.raise_signal(held[0])  # through the handler now back in place
