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
