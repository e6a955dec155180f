"""What a result records of the warnings raised while it was computed: its own thread's only."""

from __future__ import annotations

import threading
import warnings

from orl_cli.utils.caught import recorded_warnings


def test_this_threads_warnings_are_recorded_each_time():
    with recorded_warnings() as caught:
        for _ in range(2):  # the same place twice: both, not once
            warnings.warn("did not converge", UserWarning, stacklevel=1)
    assert [str(w.message) for w in caught] == ["did not converge"] * 2


def test_other_threads_and_finalisers_warnings_go_to_the_handler_before(monkeypatch):
    shown = []
    monkeypatch.setattr(warnings, "showwarning", lambda m, c, *a, **k: shown.append(str(m)))
    with warnings.catch_warnings():
        warnings.resetwarnings()
        warnings.simplefilter("default")  # shown, by the filters in place before
        with recorded_warnings() as caught:
            loop = lambda: warnings.warn("event loop", RuntimeWarning, stacklevel=1)  # noqa: E731
            t = threading.Thread(target=loop)
            t.start()
            t.join()
            warnings.warn("unclosed socket", ResourceWarning, stacklevel=1)
            warnings.warn("ours", UserWarning, stacklevel=1)
    assert [str(w.message) for w in caught] == ["ours"]
    assert shown == ["event loop", "unclosed socket"]


def test_recorders_of_threads_that_leave_out_of_order():
    """A enters, B enters, A leaves, B warns: B still records, and the handler and filters
    in place before come back when the last one leaves."""
    before_show, before_filters = warnings.showwarning, warnings.filters
    a_in, b_in, a_out, b_done = (threading.Event() for _ in range(4))
    got = {}

    def a():
        with recorded_warnings() as caught:
            a_in.set()
            b_in.wait()
            warnings.warn("A's warning", UserWarning, stacklevel=1)
        got["A"] = [str(w.message) for w in caught]
        a_out.set()

    def b():
        a_in.wait()
        with recorded_warnings() as caught:
            b_in.set()
            a_out.wait()
            warnings.warn("B's warning", UserWarning, stacklevel=1)
        got["B"] = [str(w.message) for w in caught]
        b_done.set()

    threads = [threading.Thread(target=f) for f in (a, b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert got == {"A": ["A's warning"], "B": ["B's warning"]}
    assert warnings.showwarning is before_show and warnings.filters is before_filters


def test_what_is_not_recorded_keeps_the_filters_in_place_before(monkeypatch):
    shown = []
    monkeypatch.setattr(warnings, "showwarning", lambda m, c, *a, **k: shown.append(str(m)))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=ResourceWarning)  # Python's default
        with recorded_warnings() as caught:
            warnings.warn("unclosed file", ResourceWarning, stacklevel=1)  # ignored as before
            warnings.warn("kept", UserWarning, stacklevel=1)
            with recorded_warnings() as inner:  # nested: the innermost takes it
                warnings.warn("inner", UserWarning, stacklevel=1)
    assert [str(w.message) for w in caught] == ["kept"]
    assert [str(w.message) for w in inner] == ["inner"]
    assert shown == []


def test_pythons_own_default_filters_are_read(monkeypatch):
    """Python's default filters name modules as plain strings ('__main__')."""
    shown = []
    monkeypatch.setattr(warnings, "showwarning", lambda m, c, *a, **k: shown.append(str(m)))
    with warnings.catch_warnings():
        warnings.resetwarnings()
        warnings.filters.insert(0, ("default", None, DeprecationWarning, "__main__", 0))
        warnings.filters.insert(1, ("ignore", None, DeprecationWarning, None, 0))
        with recorded_warnings():
            old = lambda: warnings.warn("old", DeprecationWarning, stacklevel=1)  # noqa: E731
            t = threading.Thread(target=old)
            t.start()
            t.join()
    assert shown == []  # not __main__: ignored, as before
