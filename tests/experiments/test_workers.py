"""orl's loky workers exit with the process that started them, SIGKILL included (issue 22)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from helpers import SAFETY_NET, alive, process_identity, wait_for

# A parent whose two workers are each in a call that holds the GIL for a minute: a thread of
# the worker that watches for its parent cannot run, only the kernel can end the worker.
PARENT = textwrap.dedent(
    """
    import ctypes, os, sys
    from pathlib import Path
    from joblib import delayed
    from orl_cli.experiments.sweep import loky_parallel

    def hold_the_gil(folder):
        Path(folder, str(os.getpid())).touch()
        ctypes.PyDLL(None).sleep(60)  # libc's sleep(3), called with the GIL held

    list(loky_parallel(2)(delayed(hold_the_gil)(sys.argv[1]) for _ in range(2)))
    """
)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_workers_end_at_once_when_the_parent_is_killed(tmp_path):
    ready = tmp_path / "ready"
    ready.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", PARENT, str(ready)], cwd=tmp_path)
    workers: list = []
    try:
        assert wait_for(lambda: len(list(ready.iterdir())) == 2, proc, what="2 workers busy")
        workers = [process_identity(int(p.name)) for p in ready.iterdir()]
        assert all(workers), "a worker ended before its parent"
        proc.send_signal(signal.SIGKILL)
        t0 = time.monotonic()
        proc.wait(timeout=SAFETY_NET)
        while any(alive(w) for w in workers) and time.monotonic() - t0 < 5:
            time.sleep(0.05)
        seconds = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for w in workers:  # a failed test leaves no worker sleeping for a minute
            if alive(w):
                os.kill(w[0], signal.SIGKILL)
    assert not any(alive(w) for w in workers), "workers outlived their parent by 5 s"
    assert seconds < 1, f"the workers outlived their parent by {seconds:.2f} s"
