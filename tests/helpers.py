"""What tests share besides fixtures (those are in conftest.py): small layouts, a terrain world,
the CLI runner's helpers and a sweep's Ctrl-C. Tests import it as ``from helpers import ...``
(``tests/`` is on pytest's ``pythonpath``)."""

from __future__ import annotations

import time
from pathlib import Path

from typer.testing import CliRunner

from orl_cli.cli import app

runner = CliRunner()  # click >= 8.2: result.stdout and result.stderr are kept apart

# 3x5 corridor: S . G in one interior row; the analytic optimal value is known (test_planning).
CORRIDOR = ("#####", "#S.G#", "#####")

# A small valid world with every cell kind: S bottom-left, G top-right, two slippery cells.
SMALL = (
    "######",
    "#...G#",
    "#.~~.#",
    "#S...#",
    "######",
)


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def ok(*args):
    res = run(*args)
    assert res.exit_code == 0, (res.stdout, res.stderr, res.exception)
    return res


def stop_after(k: int):
    """A sweep's ``on_task`` that raises KeyboardInterrupt (Ctrl-C) at the k-th task."""
    seen = []

    def on_task(key):
        seen.append(key)
        if len(seen) == k:
            raise KeyboardInterrupt

    return on_task


# --- waiting for events, not for time ------------------------------------------------------
SAFETY_NET = 300.0  # seconds: only a hung child ever waits this long, however loaded the machine


def wait_for(event, proc=None, timeout: float = SAFETY_NET, what: str = "the event") -> bool:
    """Poll ``event()`` (a file appeared, a count reached, a process gone) until it holds;
    stop early, False, when ``proc`` (a Popen) has exited first. The timeout is a safety net
    that fails the test, never the way it decides."""
    deadline = time.monotonic() + timeout
    while not event():
        if proc is not None and proc.poll() is not None:
            return bool(event())
        assert time.monotonic() < deadline, f"{what} did not happen within {timeout:.0f} s"
        time.sleep(0.02)
    return True


def process_identity(pid: int):
    """(pid, start time) of a live, non-zombie process, else None: a pid of a process that has
    ended may be given to another one (pid_max is often 32768), its start time tells them apart."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return None if fields[0] == "Z" else (pid, int(fields[19]))


def alive(identity) -> bool:
    """The process of ``process_identity`` is still running (not another one with its pid)."""
    return identity is not None and process_identity(identity[0]) == identity


def descendants(pid: int) -> set:
    """Every live descendant of pid, from /proc (children of children included), each as its
    ``process_identity``: a descendant that has ended is never confused with a new process
    that got its pid while the test waits."""
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(stat.parent.name)] = int(fields[1])
    out, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier} - out
        out |= frontier
    return {i for i in map(process_identity, out) if i is not None}


def command_line(identity) -> str:
    """The command line of the process of ``process_identity`` ("" once it has ended)."""
    try:
        text = Path(f"/proc/{identity[0]}/cmdline").read_bytes().replace(b"\0", b" ")
    except OSError:
        return ""
    return text.decode(errors="replace") if alive(identity) else ""


# A small terrain world: ice slides sideways, mud holds, a wall bounces, a cliff teleports to S.
TINY_TERRAINS = '''schema_version = 2
name = "tiny-terrains"
gamma = 0.95
layout = """
#######
#..~~G#
#.%mm.#
#S..cc#
#######
"""
[terrains.grass]
char = "."
moves = { forward = 0.85, stay = 0.15 }
observation = { mean = [1.0, 1.0], std = 0.5 }
[terrains.ice]
char = "~"
moves = { forward = 0.4, left = 0.3, right = 0.3 }
observation = { mean = [4.0, 1.0], std = 0.5 }
[terrains.mud]
char = "m"
moves = { forward = 0.25, stay = 0.75 }
observation = { mean = [1.0, 4.0], std = 0.5 }
[terrains.start]
char = "S"
like = "grass"
start = true
[terrains.wall]
char = "%"
blocking = true
[terrains.cliff]
char = "c"
teleport = "S"
reward = -10.0
[terrains.edge]
char = "#"
terminal = true
reward = -1.0
[terrains.goal]
char = "G"
terminal = true
reward = 1.0
'''


def store_of_spec(root: Path, spec_text: str, store: str = "results") -> Path:
    """A result store in ``root`` filled by the sweep of a spec file written from
    ``spec_text`` (``root/tiny.toml``); for module-scoped fixtures of tiny stores."""
    from orl_cli.experiments.specs import load_spec
    from orl_cli.experiments.sweep import run_sweep
    from orl_cli.store.results import ResultStore

    (root / "tiny.toml").write_text(spec_text)
    run_sweep(load_spec(root / "tiny.toml"), ResultStore(root / store))
    return root / store
