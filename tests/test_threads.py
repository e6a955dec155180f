"""orl_cli.threads: the one-thread BLAS limit is counted across threads."""

from __future__ import annotations

import threading

from threadpoolctl import threadpool_info

from orl_cli.threads import one_thread


def blas_threads() -> set[int]:
    return {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}


def test_limit_holds_until_the_last_of_overlapping_threads_leaves():
    before = blas_threads()
    a_in, a_out, b_checked = threading.Event(), threading.Event(), threading.Event()
    seen = {}

    def a():
        with one_thread():
            a_in.set()
            a_out.wait(10)

    def b():
        a_in.wait(10)
        with one_thread():
            a_out.set()  # a leaves while b is still inside
            ta.join(10)
            seen["b inside, a gone"] = blas_threads()
        b_checked.set()

    ta, tb = threading.Thread(target=a), threading.Thread(target=b)
    ta.start()
    tb.start()
    tb.join(10)
    assert b_checked.is_set()
    assert seen["b inside, a gone"] == {1}
    assert blas_threads() == before  # restored once both have left


def test_nested_use_in_one_thread():
    before = blas_threads()
    with one_thread():
        with one_thread():
            assert blas_threads() == {1}
        assert blas_threads() == {1}
    assert blas_threads() == before
