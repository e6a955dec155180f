"""The warnings a computation raises, recorded for its result (a task's row, a compare row, an
agent's run, ``orl fit``'s output).

``warnings.catch_warnings(record=True)`` takes every warning the process shows while it is
active, from any thread (on a dask worker, its event loop's; anywhere, the ``ResourceWarning``
of an unrelated object the garbage collector happens to finalise), and it is not safe when
threads enter and leave it in turn. Here one handler serves every recorder of the process:
it is installed by the first to enter and removed by the last to leave, whatever their
order, and it gives each warning to the innermost recorder of the thread that raised it.
Warnings of threads with no recorder, and ``ResourceWarning``s, which say nothing of a fit,
go to the handler in place before, filtered by the filters in place before (except that a
'default' or 'once' warning may then show more than once).
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import warnings
from collections.abc import Iterator

NOT_OURS = (ResourceWarning,)  # raised by finalisers, wherever the collector runs

_lock = threading.Lock()
_local = threading.local()  # .stack: this thread's open recorders, innermost last
_active = {"depth": 0, "show": None, "filters": None}  # what the first recorder replaced


@contextlib.contextmanager
def recorded_warnings() -> Iterator[list[warnings.WarningMessage]]:
    """Record every warning this thread raises in the block (each one, not once per place),
    into the list it yields."""
    caught: list[warnings.WarningMessage] = []
    _enter()
    stack = _local.__dict__.setdefault("stack", [])
    stack.append(caught)
    try:
        yield caught
    finally:
        stack.remove(caught)
        _leave()


def _enter() -> None:
    with _lock:
        if _active["depth"] == 0:  # as catch_warnings: the list replaced, the old one kept
            _active["show"], _active["filters"] = warnings.showwarning, warnings.filters
            warnings.filters = list(warnings.filters)
            warnings.simplefilter("always")  # every warning reaches _show: each is recorded
            warnings.showwarning = _show
        _active["depth"] += 1


def _leave() -> None:
    with _lock:
        _active["depth"] -= 1
        if _active["depth"] == 0:
            warnings.showwarning = _active["show"]
            warnings.filters = _active["filters"]
            warnings._filters_mutated()  # as catch_warnings does on exit
            _active["show"] = _active["filters"] = None


def _show(message, category, filename, lineno, file=None, line=None):
    stack = getattr(_local, "stack", None)
    if stack and not issubclass(category, NOT_OURS):
        stack[-1].append(warnings.WarningMessage(message, category, filename, lineno))
        return
    show, filters = _active["show"], _active["filters"]
    if show is None:  # the last recorder left meanwhile
        show, filters = warnings.showwarning, warnings.filters
    if _action(filters, str(message), category, filename, lineno) != "ignore":
        show(message, category, filename, lineno, file, line)


def _action(filters, text: str, category, filename: str, lineno: int) -> str:
    """The action the filters give a warning (the module taken from the file's name)."""
    module = _module_of(filename or "")
    for action, msg, cat, mod, ln in filters:
        if (
            _matches(msg, text)
            and issubclass(category, cat)
            and _matches(mod, module)
            and (ln == 0 or lineno == ln)
        ):
            return action
    return warnings.defaultaction


def _module_of(filename: str) -> str:
    """The module name a filter sees (warnings takes ``__name__``; a file's stem here, and
    ``__main__`` for the script that runs)."""
    main = getattr(sys.modules.get("__main__"), "__file__", None)
    if main and os.path.abspath(filename) == os.path.abspath(main):
        return "__main__"
    return os.path.splitext(os.path.basename(filename))[0]


def _matches(pattern, text: str) -> bool:
    """A filter's message or module test: None matches all, a plain string (Python's own
    default filters) exactly, a compiled pattern by ``match``."""
    if pattern is None:
        return True
    if isinstance(pattern, str):
        return pattern == text
    return pattern.match(text) is not None
