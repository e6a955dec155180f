"""What a result records of the warnings raised while it was computed: its own thread's only."""

from __future__ import annotations

import threading
import warnings

from orl_cli.caught import recorded_warnings


def test_this_threads_warnings_are_recorded_each_time():
    with recorded_warnings() as caught:
        for _ in range(2):  # the same place twice: both, not once
            warnings.warn("did not converge", UserWarning, stacklevel=1)
    assert [str(w.message) for w in caught] == ["did not converge"] * 2


def test_other_threads_and_finalisers_warnings_go_to_the_handler_before(monkeypatch):
    shown = []
    monkeypatch.setattr(warnings, "showwarning", lambda m, c, *a, **k: shown.append(str(m)))
    with recorded_warnings() as caught:
        loop = lambda: warnings.warn("event loop", RuntimeWarning, stacklevel=1)  # noqa: E731
        t = threading.Thread(target=loop)
        t.start()
        t.join()
        warnings.warn("unclosed socket", ResourceWarning, stacklevel=1)
        warnings.warn("ours", UserWarning, stacklevel=1)
    assert [str(w.message) for w in caught] == ["ours"]
    assert shown == ["event loop", "unclosed socket"]
    assert warnings.showwarning is not None and "ours" not in shown
