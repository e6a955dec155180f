"""The warnings a computation raises, recorded for its result (a task's row, a compare row, an
agent's run, ``orl fit``'s output).

``warnings.catch_warnings(record=True)`` takes every warning the process shows while it is
active, from any thread: on a dask worker that includes its event loop's, and anywhere the
``ResourceWarning`` of an unrelated object the garbage collector happens to finalise. Neither
says anything about a fit, so neither is recorded here: both go to the handler in place
before (stderr by default), as they would have without us.
"""

from __future__ import annotations

import contextlib
import threading
import warnings
from collections.abc import Iterator

NOT_OURS = (ResourceWarning,)  # raised by finalisers, wherever the collector runs


@contextlib.contextmanager
def recorded_warnings() -> Iterator[list[warnings.WarningMessage]]:
    """Record every warning this thread raises in the block (each one, not once per place:
    the filter is 'always' inside), into the list it yields."""
    owner, caught = threading.get_ident(), []
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        previous = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if threading.get_ident() == owner and not issubclass(category, NOT_OURS):
                caught.append(warnings.WarningMessage(message, category, filename, lineno))
            else:
                previous(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        yield caught
