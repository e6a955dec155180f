"""Every bad input is a clean error (issue 22, the surfaces added last: terrain files, gym and
CSV sources, truth and reward files, ``orl learn``, paths, specs): exit status 2, one line on
stderr starting 'error:', no traceback, nothing written. Where an input is accepted at the edge
of a range (gamma, magnitudes), the number computed there is checked against a closed form.
"""

from __future__ import annotations

import json

import pytest
from helpers import CORRIDOR
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from test_bad_inputs import _dataset, _spec, _spec_with, check_clean_error, runner

from orl_cli.cli.app import app
from orl_cli.planning.solve import TIE_TOL
from orl_cli.utils.limits import GAMMA_MAX, PLAN_TIE_TOL, gamma_bound

TOO_CLOSE = "too close to 1"
TERRAIN = '''schema_version = 2
name = "t"
gamma = {gamma}
layout = """
#####
#S.G#
#####
"""
[terrains.floor]
char = "."
moves = {{ forward = 0.7, stay = 0.3 }}
[terrains.start]
char = "S"
like = "floor"
start = true
[terrains.edge]
char = "#"
terminal = true
reward = {edge}
[terrains.goal]
char = "G"
terminal = true
reward = {goal}
'''


def _file(tmp, name, text):
    path = tmp / "in" / name
    path.parent.mkdir(exist_ok=True)
    path.write_text(text)
    return path


def _layout(tmp):
    return _file(tmp, "corridor.txt", "\n".join(CORRIDOR) + "\n")


def _terrain(tmp, gamma=0.99, goal=1.0, edge=-1.0):
    return _file(tmp, "t.toml", TERRAIN.format(gamma=gamma, goal=goal, edge=edge))


def _edited_world(ds, **changes):
    """A dataset whose world.json was edited by hand."""
    path = ds / "world.json"
    data = json.loads(path.read_text())
    data.update(changes)
    path.write_text(json.dumps(data))
    return ds


# --- class 1: gamma near 1 -------------------------------------------------------------------
NEAR_ONE = "0.9999999999"
GAMMA_CASES = {
    "world show": lambda t: ["world", "show", "--gamma", NEAR_ONE],
    "world show 1 - 1e-7": lambda t: ["world", "show", "--gamma", "0.9999999"],
    "world show layout": lambda t: ["world", "show", _layout(t), "--gamma", NEAR_ONE],
    "data": lambda t: ["data", "--out", t / "out", "--gamma", NEAR_ONE],
    "learn": lambda t: ["learn", "--steps", "10", "--gamma", NEAR_ONE],
    "eval, edited world.json": lambda t: ["eval", _edited_world(_dataset(t), gamma=1 - 1e-10)],
    "compare, edited world.json": lambda t: [
        "compare",
        _edited_world(_dataset(t), gamma=1 - 1e-10),
        "-m",
        "Single task",
    ],
    "terrain file": lambda t: ["world", "show", _terrain(t, gamma=NEAR_ONE)],
    "terrain, small rewards": lambda t: ["world", "show", _terrain(t, 0.99999, 1e-3, -1e-3)],
    "terrain, tiny rewards": lambda t: ["world", "show", _terrain(t, 0.5, 1e-8, 0.0)],
    "spec gamma": lambda t: ["run", _spec_with(t, gamma=NEAR_ONE), "--results", t / "s"],
    "spec vary gamma": lambda t: [
        "run",
        _spec_with(t, vary=f"{{ gamma = [0.9, {NEAR_ONE}] }}"),
        "--results",
        t / "s",
    ],
}


def test_class1_the_bound_is_the_planners_tie_tolerance():
    assert PLAN_TIE_TOL == TIE_TOL
    assert gamma_bound(1.0) == GAMMA_MAX == 0.999999
    assert gamma_bound(1e-3) == pytest.approx(0.999)
    assert gamma_bound(0.0) == GAMMA_MAX


@pytest.mark.parametrize("case", list(GAMMA_CASES))
def test_class1_gamma_too_close_to_1_is_refused_with_the_bound(tmp_path, case):
    args = GAMMA_CASES[case](tmp_path)
    line = check_clean_error(tmp_path, args)
    assert TOO_CLOSE in line or "too small to plan with" in line, line
    if TOO_CLOSE in line:
        assert "give gamma <= 0.99" in line, line


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(gap=st.floats(min_value=1e-300, max_value=1 - GAMMA_MAX, exclude_max=True))
def test_class1_any_gamma_beyond_the_bound_is_refused(tmp_path, gap):
    gamma = 1.0 - gap
    if gamma <= GAMMA_MAX:
        return
    line = check_clean_error(tmp_path, ["world", "show", "--gamma", repr(gamma)])
    assert "give gamma <= 0.999999" in line, line


def _corridor_value(gamma: float, p: float) -> float:
    """S -> . -> G with moves that fail (stay) with probability p: reward 1 on reaching G."""
    step = (1 - p) / (1 - p * gamma)
    return gamma * step * step


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    gamma=st.one_of(
        st.floats(min_value=0.0, max_value=GAMMA_MAX),
        st.floats(min_value=0.999, max_value=GAMMA_MAX),
        st.just(GAMMA_MAX),
    ),
    p=st.one_of(st.floats(min_value=0.0, max_value=0.99), st.just(0.0), st.just(0.99)),
)
def test_class1_accepted_gamma_gives_the_exact_optimal_value(tmp_path, gamma, p):
    args = ["world", "show", _layout(tmp_path), "--gamma", repr(gamma), "--fail-normal", repr(p)]
    res = runner.invoke(app, [str(a) for a in args] + ["--json"])
    assert res.exit_code == 0, res.output
    got = json.loads(res.stdout)["optimal_value"]
    assert got == pytest.approx(_corridor_value(gamma, p), rel=1e-9, abs=1e-12)


def test_class1_the_paper_world_at_the_bound_is_not_zero():
    """The issue's case: the optimum at gamma = 1 - 1e-9 was 0.0 (a tie chose a loop)."""
    res = runner.invoke(app, ["world", "show", "--gamma", repr(GAMMA_MAX), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["optimal_value"] == pytest.approx(1.0, abs=1e-3)


# --- class 2: finite numbers too large for float64 --------------------------------------------
def _with_column(ds, table, column, value):
    """A dataset whose ``table`` has ``column`` set to ``value`` (every row)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = ds / table
    t = pq.read_table(path)
    col = pa.array([value] * t.num_rows, type=pa.float64())
    t = (
        t.set_column(t.column_names.index(column), column, col)
        if column in t.column_names
        else (t.append_column(column, col))
    )
    pq.write_table(t, path)
    return ds


HUGE = ["1e308", "1.7976931348623157e308", "1e101", "-1e200"]
MAGNITUDE_CASES = {
    **{f"data --obs-means {v}": ("data", "--obs-means", f"{v},1:4,4") for v in HUGE},
    **{f"data --obs-std {v}": ("data", "--obs-std", v) for v in HUGE if v[0] != "-"},
    **{f"terrain reward {v}": ("terrain", v) for v in HUGE},
    "terrain edge reward": lambda t: [
        "data",
        "--layout",
        _terrain(t, edge="-1e308"),
        "--out",
        t / "o",
    ],
    "terrain observation mean": lambda t: [
        "world",
        "show",
        _file(
            t,
            "o.toml",
            TERRAIN.format(gamma=0.99, goal=1, edge=-1).replace(
                'char = "."\n', 'char = "."\nobservation = { mean = [1e300, 1.0] }\n'
            ),
        ),
    ],
    "terrain observation std": lambda t: [
        "data",
        "--layout",
        _file(
            t,
            "o.toml",
            TERRAIN.format(gamma=0.99, goal=1, edge=-1).replace(
                'char = "."\n', 'char = "."\nobservation = { std = 1e300 }\n'
            ),
        ),
        "--out",
        t / "o",
    ],
    "dataset reward column": lambda t: [
        "eval",
        _with_column(_dataset(t), "transitions.parquet", "reward", 1e308),
        "--rewards",
        "data",
    ],
    "dataset observation": lambda t: [
        "compare",
        _with_column(_dataset(t), "observations.parquet", "obs_0", 1e200),
        "-m",
        "Single task",
    ],
    "spec obs_std": lambda t: ["run", _spec_with(t, obs_std="1e308"), "--results", t / "s"],
}


@pytest.mark.parametrize("case", list(MAGNITUDE_CASES))
def test_class2_numbers_float64_cannot_compute_with_are_refused(tmp_path, case):
    make = MAGNITUDE_CASES[case]
    if callable(make):
        args = make(tmp_path)
    elif make[0] == "data":
        args = ["data", "--out", tmp_path / "out", *make[1:]]
    elif make[0] == "terrain":
        args = ["world", "show", _terrain(tmp_path, goal=make[1])]
    line = check_clean_error(tmp_path, args)
    assert "1e+100" in line or "too large" in line, line


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(exponent=st.floats(min_value=100.0001, max_value=308.25))
def test_class2_any_reward_beyond_the_limit_is_refused(tmp_path, exponent):
    check_clean_error(
        tmp_path, ["world", "show", _terrain(tmp_path, goal=repr(10**exponent))], "1e+100"
    )


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(exponent=st.floats(min_value=-6, max_value=100))
def test_class2_accepted_rewards_give_the_exact_value(tmp_path, exponent):
    """Rewards up to the limit: the corridor's value (moves succeed with probability 0.7) is
    the reward times the closed form, finite, valid JSON."""
    reward = 10**exponent
    res = runner.invoke(
        app, ["world", "show", str(_terrain(tmp_path, goal=repr(reward))), "--json"]
    )
    assert res.exit_code == 0, res.output
    got = json.loads(res.stdout)["optimal_value"]
    assert got == pytest.approx(reward * _corridor_value(0.99, 0.3), rel=1e-9)


# --- class 3: options silently ignored, information silently lost -----------------------------
TERRAINS_3 = "terrains-3.toml"
WALLED = TERRAIN.format(gamma=0.99, goal=1, edge=-1).replace("#S.G#", "#S%G#") + (
    '[terrains.wall]\nchar = "%"\nblocking = true\n'
)
NO_END = TERRAIN.format(gamma=0.99, goal=1, edge=-1).replace(
    "terminal = true", "moves = { forward = 1.0 }"
)


def _world_file(name):
    from importlib.resources import files

    return str(files("orl_cli") / "data" / "worlds" / name)


def _gym(*args):
    pytest.importorskip("gymnasium")
    return lambda t: ["data", "--from-gym", "FrozenLake-v1", "--out", t / "out", *args]


IGNORED_CASES = {
    "gym --fail-slippery": _gym("--fail-slippery", "0.5"),
    "gym --fail-normal": _gym("--fail-normal", "0.2"),
    "gym --obs-std": _gym("--obs-std", "2"),
    "gym --obs-means": _gym("--obs-means", "1,1:2,2"),
    "gym all four": _gym(
        "--obs-std", "2", "--obs-means", "0,0:9,9", "--fail-normal", "0", "--fail-slippery", "1"
    ),
    "gym --obs-dim 1": _gym("--obs-dim", "1"),
    "terrain data --obs-dim 1": lambda t: [
        "data",
        "--layout",
        _world_file(TERRAINS_3),
        "--obs-dim",
        "1",
        "--out",
        t / "out",
    ],
    "terrain learn --obs-dim 1": lambda t: [
        "learn",
        "--world",
        _world_file(TERRAINS_3),
        "--obs-dim",
        "1",
        "--steps",
        "10",
    ],
    "terrain spec obs_dims = [1, 2]": lambda t: [
        "run",
        _spec_with(t, world=f'"{_world_file(TERRAINS_3)}"', obs_dims="[2, 1]"),
        "--results",
        t / "s",
    ],
    "unreachable goal: world show": lambda t: ["world", "show", _file(t, "w.toml", WALLED)],
    "unreachable goal: data": lambda t: [
        "data",
        "--layout",
        _file(t, "w.toml", WALLED),
        "--out",
        t / "out",
    ],
    "unreachable goal: learn": lambda t: [
        "learn",
        "--world",
        _file(t, "w.toml", WALLED),
        "--steps",
        "10",
    ],
    "unreachable goal: spec": lambda t: [
        "run",
        _spec_with(t, world=f'"{_file(t, "w.toml", WALLED)}"'),
        "--results",
        t / "s",
    ],
    "no terminal: world show": lambda t: ["world", "show", _file(t, "w.toml", NO_END)],
    "no terminal: data": lambda t: [
        "data",
        "--layout",
        _file(t, "w.toml", NO_END),
        "--out",
        t / "o",
    ],
}


@pytest.mark.parametrize("case", list(IGNORED_CASES))
def test_class3_options_that_would_be_ignored_or_lose_information_are_refused(tmp_path, case):
    line = check_clean_error(tmp_path, IGNORED_CASES[case](tmp_path))
    assert any(
        word in line
        for word in (
            "leave them out with --from-gym",
            "informative dimensions",
            "terminal",
            "can be reached",
        )
    ), line


def test_class3_the_same_map_as_a_layout_is_refused_too(tmp_path):
    walled = _file(tmp_path, "w.txt", "#####\n#S#G#\n#####\n")
    check_clean_error(tmp_path, ["world", "show", walled], "cannot be reached")


def test_class3_a_goal_reached_through_a_teleport_is_accepted(tmp_path):
    """Reachability follows the world's dynamics, not only neighbouring cells: S, a gate that
    teleports past a wall onto L, then G; the corridor's value."""
    text = TERRAIN.format(gamma=0.99, goal=1, edge=-1)
    text = text.replace("#####\n#S.G#\n#####", "#######\n#ST%LG#\n#######") + (
        '[terrains.wall]\nchar = "%"\nblocking = true\n'
        '[terrains.gate]\nchar = "T"\nteleport = "L"\n'
        '[terrains.landing]\nchar = "L"\nlike = "floor"\n'
    )
    res = runner.invoke(app, ["world", "show", str(_file(tmp_path, "t.toml", text)), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["optimal_value"] == pytest.approx(
        _corridor_value(0.99, 0.3), rel=1e-9
    )


# --- class 4: rich markup in paths and names -------------------------------------------------
MARKUP_NAMES = ["runs[/old]", "runs[x]", "[bold red]loud", "a[/]b", "[link=file:///etc]x"]


@pytest.mark.parametrize("name", MARKUP_NAMES)
def test_class4_paths_with_markup_are_printed_as_they_are(tmp_path, name):
    out = tmp_path / name  # a name with '/' is a directory inside: still the text given
    res = runner.invoke(app, ["data", "-n", "20", "--out", str(out)])
    assert res.exit_code == 0, (res.output, res.exception)
    assert str(out) in res.stderr, res.stderr
    model = out / "m.parquet"
    for args in (["fit", out, "--out", model], ["plan", out, "--out", out / "p.parquet"]):
        res = runner.invoke(app, [str(a) for a in args])
        assert res.exit_code == 0, (res.output, res.exception)
        assert "Traceback" not in res.output


@pytest.mark.parametrize("name", MARKUP_NAMES)
def test_class4_errors_quote_markup_paths_as_they_are(tmp_path, name):
    missing = tmp_path / "none" / name
    line = check_clean_error(tmp_path, ["fit", missing, "--out", tmp_path / "m.parquet"])
    assert str(missing) in line, line
    line = check_clean_error(tmp_path, ["world", "show", missing])
    assert str(missing) in line, line


def test_class4_a_spec_name_with_markup_is_shown_as_is(tmp_path):
    spec = _spec(tmp_path, name="[bold]s.toml")
    store = tmp_path / "st[/b]"
    res = runner.invoke(app, ["run", str(spec), "--results", str(store), "-q"])
    assert res.exit_code == 0, res.output
    assert str(store) in res.stderr, res.stderr
    res = runner.invoke(app, ["results", str(store)])
    assert res.exit_code == 0 and "Traceback" not in res.output, res.output
    assert "st[/b]" in res.stdout, res.stdout


# --- class 5: long names -----------------------------------------------------------------------
def _name(size: int, char: str, suffix: str = "") -> str:
    """A file name of exactly ``size`` bytes in UTF-8 (``char`` of 1 or 2 bytes, then suffix)."""
    room = size - len(suffix)
    width = len(char.encode())
    return char * (room // width) + "a" * (room % width) + suffix


@settings(
    max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(size=st.integers(min_value=241, max_value=255), char=st.sampled_from(["a", "é"]))
def test_class5_any_legal_name_length_is_written(tmp_path, size, char):
    """The temporary name beside a file is 14 bytes longer: it is cut to stay legal."""
    work = tmp_path / f"{size}-{len(char.encode())}"
    work.mkdir()
    ds = work / _name(size, char)
    commands = [
        ["data", "-n", "20", "--out", ds],
        ["fit", ds, "-m", "Single task", "--out", work / _name(size, char, ".parquet")],
        ["plan", ds, "--out", work / _name(size, char, ".p.parquet")],
        ["export", ds, "--to", "npz", "--out", work / _name(size, char, ".npz")],
        ["world", "show", "--png", work / _name(size, char, ".png")],
    ]
    for args in commands:
        res = runner.invoke(app, [str(a) for a in args])
        assert res.exit_code == 0, (args[0], size, res.output, res.exception)
    assert not [p for p in work.rglob("*") if p.name.endswith(".tmp")]
    assert len(list(work.iterdir())) == 5


LONG = "x" * 256
LONG_CASES = {
    "data --out": lambda t: ["data", "--out", t / LONG],
    "data --out inside": lambda t: ["data", "--out", t / LONG / "d"],
    "fit --out": lambda t: ["fit", _dataset(t), "--out", t / (LONG + ".parquet")],
    "plan --out": lambda t: ["plan", _dataset(t), "--out", t / LONG],
    "export --out": lambda t: ["export", _dataset(t), "--to", "npz", "--out", t / LONG],
    "world show --png": lambda t: ["world", "show", "--png", t / (LONG + ".png")],
    "run --results": lambda t: ["run", _spec(t), "--results", t / LONG],
    "report --out": lambda t: ["report", t / "none", "--out", t / (LONG + ".md")],
    "eval dataset": lambda t: ["eval", t / ("é" * 200)],
}


@pytest.mark.parametrize("case", list(LONG_CASES))
def test_class5_a_name_no_file_system_takes_is_one_line(tmp_path, case):
    check_clean_error(tmp_path, LONG_CASES[case](tmp_path), "give a shorter name")


# --- class 6: read-only destinations and special files -----------------------------------------
@pytest.fixture
def read_only(tmp_path, monkeypatch):
    """``tmp_path / "ro"``, a directory that behaves as on a read-only file system."""
    import errno
    import os
    import tempfile

    ro = tmp_path / "ro"
    ro.mkdir()
    real_access, real_mkstemp = os.access, tempfile.mkstemp

    def inside(p):
        return p is not None and os.path.abspath(p).startswith(str(ro))

    def access(p, mode, *a, **k):
        return False if inside(p) and mode & os.W_OK else real_access(p, mode, *a, **k)

    def mkstemp(*a, dir=None, **k):
        if inside(dir):
            raise OSError(errno.EROFS, "Read-only file system")
        return real_mkstemp(*a, dir=dir, **k)

    monkeypatch.setattr(os, "access", access)
    monkeypatch.setattr(tempfile, "mkstemp", mkstemp)
    return ro


READ_ONLY_CASES = {
    "plan --out": lambda t, ro: ["plan", _dataset(t), "--out", ro / "p.parquet"],
    "plan --png": lambda t, ro: [
        "plan",
        _dataset(t),
        "--out",
        t / "p.parquet",
        "--png",
        ro / "p.png",
    ],
    "export --out": lambda t, ro: ["export", _dataset(t), "--to", "npz", "--out", ro / "e.npz"],
    "world show --png": lambda t, ro: ["world", "show", "--png", ro / "w.png"],
    "fit --out": lambda t, ro: ["fit", _dataset(t), "-m", "Single task", "--out", ro / "m.pq"],
    "learn --out": lambda t, ro: ["learn", "--steps", "20", "--out", ro / "l.parquet"],
}


@pytest.mark.parametrize("case", list(READ_ONLY_CASES))
def test_class6_a_read_only_destination_is_one_line_before_any_work(tmp_path, read_only, case):
    line = check_clean_error(tmp_path, READ_ONLY_CASES[case](tmp_path, read_only))
    assert "cannot write" in line, line


def _fifo(path):
    import os

    path.parent.mkdir(parents=True, exist_ok=True)
    path.unlink(missing_ok=True)
    os.mkfifo(path)
    return path


FIFO_CASES = {
    "truth.parquet": lambda t: ["eval", _fifo(_dataset(t) / "truth.parquet").parent],
    "world.json": lambda t: ["eval", _fifo(_dataset(t) / "world.json").parent],
    "transitions.parquet": lambda t: ["eval", _fifo(_dataset(t) / "transitions.parquet").parent],
    "model file": lambda t: ["eval", _dataset(t), "--model", _fifo(t / "in" / "m.parquet")],
    "layout": lambda t: ["world", "show", _fifo(t / "in" / "w.txt")],
    "world toml": lambda t: ["world", "show", _fifo(t / "in" / "w.toml")],
    "spec": lambda t: ["run", _fifo(t / "in" / "s.toml"), "--results", t / "s"],
}


@pytest.mark.parametrize("case", list(FIFO_CASES))
def test_class6_a_fifo_is_never_opened(tmp_path, case):
    line = check_clean_error(tmp_path, FIFO_CASES[case](tmp_path))
    assert "regular file" in line or "not found: give a TOML file" in line, line


def test_class6_an_existing_dataset_directory_is_staged_inside_it(tmp_path, monkeypatch):
    """A mount point cannot be renamed over: the files are staged in the directory itself."""
    import tempfile

    out = tmp_path / "mnt"
    out.mkdir()
    seen = []
    real = tempfile.mkdtemp

    def mkdtemp(*a, dir=None, **k):
        seen.append(dir)
        return real(*a, dir=dir, **k)

    monkeypatch.setattr(tempfile, "mkdtemp", mkdtemp)
    for _ in range(2):  # empty, then holding a dataset
        res = runner.invoke(app, ["data", "-n", "20", "--out", str(out)])
        assert res.exit_code == 0, res.output
    assert seen == [out, out]
    assert sorted(p.name for p in out.iterdir()) == [
        "observations.parquet",
        "regions.parquet",
        "transitions.parquet",
        "world.json",
    ]


# --- class 12: control and bidi characters from world files ------------------------------------
BAD_CHARS = ["\x1b", "\u202e", "\u2066", "\x9b", "\u200f"]


@pytest.mark.parametrize("bad", BAD_CHARS)
def test_class12_world_show_never_echoes_control_characters(tmp_path, bad):
    esc = f"\\u{ord(bad):04x}"  # TOML's escape: raw control characters are not TOML
    text = TERRAIN.format(gamma=0.99, goal=1, edge=-1)
    text = text.replace("[terrains.floor]", f'[terrains."fl{esc}[31moor{esc}"]')
    text = text.replace('like = "floor"', f'like = "fl{esc}[31moor{esc}"')
    path = tmp_path / "in" / "w.toml"
    path.parent.mkdir()
    path.write_text(text, encoding="utf-8")
    res = runner.invoke(app, ["world", "show", str(path)])
    assert res.exit_code == 0, res.output
    assert bad not in res.output, repr(res.output)
    assert "fl[31moor" in res.stdout  # the name, shown as plain text
    res = runner.invoke(app, ["world", "show", str(path), "--json"])
    assert res.exit_code == 0 and bad not in res.stdout  # JSON escapes it
    # as a map character it is refused: a cell must show as one printable character
    text = TERRAIN.format(gamma=0.99, goal=1, edge=-1)
    text = text.replace('char = "."', f'char = "{esc}"').replace("#S.G#", f"#S{esc}G#")
    path.write_text(text, encoding="utf-8")
    line = check_clean_error(tmp_path, ["world", "show", path], "one printable character")
    assert bad not in line


@pytest.mark.parametrize("bad", BAD_CHARS)
def test_class12_errors_never_echo_control_characters(tmp_path, bad):
    missing = tmp_path / f"no{bad}file.txt"
    line = check_clean_error(tmp_path, ["world", "show", missing])
    assert bad not in line and "nofile.txt" in line, repr(line)


@pytest.mark.parametrize("bad", BAD_CHARS)
def test_class12_messages_never_echo_control_characters_of_paths(tmp_path, bad):
    # a legal file name holding a control character: written, its name printed without it
    out = tmp_path / f"w{bad}[31m.txt"
    res = runner.invoke(app, ["world", "random", "--size", "5", "--out", str(out)])
    assert res.exit_code == 0 and out.exists(), res.output
    assert bad not in res.stderr and "w[31m.txt" in res.stderr, repr(res.stderr)


# --- class 10: specs checked completely before the store is written ----------------------------
def _empty_dataset(tmp):
    import pyarrow.parquet as pq

    ds = _dataset(tmp, name="empty")
    table = pq.read_table(ds / "transitions.parquet")
    pq.write_table(table.slice(0, 0), ds / "transitions.parquet")
    return ds


def _run(t, spec, *extra):
    return ["run", spec, "--results", t / "store", "-q", *extra]


LONG = "a" * 300
LATE_CASES = {
    "vary values equal once formatted": lambda t: _run(
        t, _spec_with(t, vary="{obs_std = [0.5, 0.5000001]}")
    ),
    "vary values 1 and 1.0": lambda t: _run(t, _spec_with(t, vary="{obs_std = [1, 1.0]}")),
    "folds above N": lambda t: _run(t, _spec_with(t, methods='["Sim(CV, folds=1000)"]')),
    "default folds above N": lambda t: _run(t, _spec_with(t, methods='["Sim(CV)"]', ns="[3]")),
    "dataset with no transitions": lambda t: _run(
        t, _spec_with(t, dataset=f'"{_empty_dataset(t)}"', obs_dims="[2]")
    ),
    "300-byte name": lambda t: _run(t, _spec_with(t, name=f'"{LONG}"')),
    "300-byte run id": lambda t: _run(t, _spec(t), "--run-id", LONG),
    "unreachable scheduler": lambda t: _run(
        t, _spec(t), "--backend", "dask", "--scheduler", "tcp://127.0.0.1:1"
    ),
    "scheduler port out of range": lambda t: _run(
        t, _spec(t), "--backend", "dask", "--scheduler", "tcp://127.0.0.1:99999"
    ),
    "learn --out a directory": lambda t: [
        "learn",
        "--steps",
        "20",
        "--out",
        _file(t, "x", "").parent,
    ],
    "export --out a directory": lambda t: ["export", _dataset(t), "--to", "npz", "--out", t],
}


@pytest.mark.parametrize("case", list(LATE_CASES))
def test_class10_specs_and_destinations_are_checked_before_anything_is_written(tmp_path, case):
    check_clean_error(tmp_path, LATE_CASES[case](tmp_path))
    assert not (tmp_path / "store").exists()


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    x=st.floats(1e-3, 1e3),
    rel=st.floats(-1e-7, 1e-7),
)
def test_class10_any_vary_values_that_name_one_variant_are_refused(tmp_path, x, rel):
    y = x * (1 + rel)
    assume(f"{x:g}" == f"{y:g}")  # one name; values that do not share one run as two
    spec = _spec_with(tmp_path, vary=f"{{obs_std = [{x!r}, {y!r}]}}")
    check_clean_error(tmp_path, _run(tmp_path, spec), "vary.obs_std")


@pytest.mark.parametrize(
    "values, says",
    [("[1, 1.0]", "1 and 1.0 are the same number"), ("[0.5, 0.5000001]", "both name the variant")],
)
def test_class14_vary_says_why_two_values_are_one(tmp_path, values, says):
    spec = _spec_with(tmp_path, vary=f"{{obs_std = {values}}}")
    check_clean_error(tmp_path, _run(tmp_path, spec), says)


# --- class 11: SIGTERM outside sweeps leaves no temporary file ---------------------------------
def _sigterm_on_write(monkeypatch):
    """SIGTERM to this process as a file is moved into place (its temporary file or staged
    directory exists, complete): the moment os._exit used to leave them behind."""
    import os
    import signal

    real = os.replace

    def killed(src, dst, *args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        real(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", killed)


SIGTERM_CASES = {
    "data": lambda t: ["data", "--out", t / "d", "-n", "50"],
    "export": lambda t: ["export", _dataset(t), "--to", "npz", "--out", t / "e.npz"],
    "fit": lambda t: ["fit", _dataset(t), "-m", "Single task", "--out", t / "m.parquet"],
    "plan": lambda t: ["plan", _dataset(t), "--out", t / "p.parquet"],
    "learn": lambda t: ["learn", "--steps", "20", "--out", t / "l.parquet"],
    "world random": lambda t: ["world", "random", "--size", "5", "--out", t / "w.txt"],
}


@pytest.mark.parametrize("case", list(SIGTERM_CASES))
def test_class11_sigterm_outside_sweeps_leaves_nothing_half_written(tmp_path, monkeypatch, case):
    from test_bad_inputs import snapshot

    args = [str(a) for a in SIGTERM_CASES[case](tmp_path)]
    before = snapshot(tmp_path)
    _sigterm_on_write(monkeypatch)
    res = runner.invoke(app, args)
    assert res.exit_code == 143, (res.output, res.exception)
    assert isinstance(res.exception, SystemExit) and "Traceback" not in res.output
    assert res.stderr.splitlines()[-1].startswith("terminated:"), res.stderr
    assert snapshot(tmp_path) == before  # no temporary file, no staged directory, no output


# --- class 8: parsers ------------------------------------------------------------------------
def _terrain_edit(t, old, new, name="t.toml"):
    return _file(t, name, TERRAIN.format(gamma=0.99, goal=1, edge=-1).replace(old, new))


def _json_world(t, old, new):
    from orl_cli.world.files import read_world_file

    text = json.dumps(read_world_file(_terrain(t)).to_dict())
    return _file(t, "w.json", text.replace(old, new))


def _task_edit(t, column_values):
    """A finished store whose one task file has its method column replaced."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from test_bad_inputs import _store

    store = _store(t)
    (task,) = store.glob("*/*/*.parquet")
    table = pq.read_table(task)
    i = table.schema.get_field_index("method")
    col = pa.array([column_values] * table.num_rows, pa.string())
    pq.write_table(table.set_column(i, pa.field("method", pa.string()), col), task)
    return store


DEEP = "[" * 1000 + "]" * 1000
PARSER_CASES = {
    "TOML 1000 deep": lambda t: ["world", "show", _file(t, "d.toml", f"x = {DEEP}\n")],
    "TOML tables 1000 deep": lambda t: [
        "world",
        "show",
        _file(t, "d.toml", "a = " + "{b = " * 1000 + "1" + "}" * 1000 + "\n"),
    ],
    "spec 1000 deep": lambda t: ["run", _spec(t, f"x = {DEEP}\n"), "--results", t / "s"],
    "JSON 1000 deep": lambda t: ["world", "show", _file(t, "d.json", DEEP)],
    "like a list": lambda t: ["world", "show", _terrain_edit(t, 'like = "floor"', 'like = ["g"]')],
    "like a cycle": lambda t: [
        "world",
        "show",
        _terrain_edit(t, "[terrains.floor]\n", '[terrains.floor]\nlike = "start"\n'),
    ],
    "colour no colour": lambda t: [
        "world",
        "show",
        _terrain_edit(t, 'char = "."', 'char = "."\ncolour = "notacolour"'),
        "--png",
        t / "w.png",
    ],
    "colour a number": lambda t: [
        "world",
        "show",
        _terrain_edit(t, 'char = "."', 'char = "."\ncolour = 5'),
    ],
    "lone surrogate char": lambda t: [
        "world",
        "show",
        _json_world(t, '"char": "."', '"char": "\\ud800"'),
    ],
    "lone surrogate name": lambda t: [
        "world",
        "show",
        _json_world(t, '"name": "floor"', '"name": "fl\\udc80"'),
    ],
    "schema_version 2.0": lambda t: [
        "world",
        "show",
        _terrain_edit(t, "schema_version = 2", "schema_version = 2.0"),
    ],
    "task file: null method, report": lambda t: ["report", _task_edit(t, None)],
    "task file: null method, figures": lambda t: [
        "figures",
        _task_edit(t, None),
        "--out",
        t / "f",
    ],
    "task file: 100000-character label": lambda t: ["report", _task_edit(t, "x" * 100_000)],
}


@pytest.mark.parametrize("case", list(PARSER_CASES))
def test_class8_parsers_refuse_in_one_line(tmp_path, case):
    check_clean_error(tmp_path, PARSER_CASES[case](tmp_path), absent=("\ud800",))


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(depth=st.integers(1, 3000), kind=st.sampled_from(["toml", "json"]))
def test_class8_any_nesting_depth_is_one_line(tmp_path, depth, kind):
    deep = "[" * depth + "1" + "]" * depth
    text = f"x = {deep}\n" if kind == "toml" else f'{{"x": {deep}}}'
    path = tmp_path / "in" / f"d{depth}.{kind}"
    path.parent.mkdir(exist_ok=True)
    path.write_text(text)
    line = check_clean_error(tmp_path, ["world", "show", path])
    assert ("nested too deeply" in line) == (depth + 1 > 32), line


def test_class8_what_parses_is_read_as_written(tmp_path):
    # a byte-order mark is no reason to refuse a file
    path = _file(tmp_path, "bom.toml", "\ufeff" + TERRAIN.format(gamma=0.99, goal=1, edge=-1))
    res = runner.invoke(app, ["world", "show", str(path)])
    assert res.exit_code == 0, res.output
    # a colour name both the terminal and the figures show, as the hex they are given
    path = _terrain_edit(tmp_path, 'char = "."', 'char = "."\ncolour = "Orange"', "c.toml")
    res = runner.invoke(app, ["world", "show", str(path), "--png", str(tmp_path / "c.png")])
    assert res.exit_code == 0 and (tmp_path / "c.png").stat().st_size > 0, res.output
    from orl_cli.world.files import read_world_file

    assert read_world_file(path).terrain_set[0].colour == "#ffa500"


def test_class8_a_uint64_reward_column_is_read_as_its_number(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from orl_cli.datasets.dataset import load_dataset

    ds = _dataset(tmp_path)
    t0 = pq.read_table(ds / "transitions.parquet")
    t = t0.append_column("reward", pa.array([2**64 - 1] * t0.num_rows, pa.uint64()))
    pq.write_table(t.replace_schema_metadata(t0.schema.metadata), ds / "transitions.parquet")
    assert (load_dataset(ds).rewards == float(2**64 - 1)).all()
    res = runner.invoke(app, ["fit", str(ds), "-m", "Single task", "--out", str(tmp_path / "m")])
    assert res.exit_code == 0, res.output


MANIFEST_EDITS = {"obs_std": "x", "obs_means": [1, 2], "layout": 5, "gamma": "a", "dataset": 5}


@pytest.mark.parametrize("field", list(MANIFEST_EDITS))
def test_class8_a_hand_edited_manifest_spec_skips_its_world_figure(tmp_path, field):
    from test_bad_inputs import _store

    store = _store(tmp_path)
    m = json.loads((store / "manifest.json").read_text())
    (entry,) = m["experiments"].values()
    entry["spec"][field] = MANIFEST_EDITS[field]
    (store / "manifest.json").write_text(json.dumps(m))
    res = runner.invoke(app, ["figures", str(store), "--out", str(tmp_path / "f")])
    assert res.exit_code == 0 and "Traceback" not in res.output, (res.output, res.exception)


# --- class 13: links inside the store that stay inside ------------------------------------------
def _linked_store(t, how):
    import os
    import shutil

    from test_bad_inputs import _store

    s = _store(t)
    run = s / "tiny" / "main"
    if how == "task file":
        (s / "keep").mkdir()
        (task,) = run.glob("*.parquet")
        shutil.move(task, s / "keep" / task.name)
        os.symlink(f"../../keep/{task.name}", task)
    elif how in ("run dir to a dot name", "run dir to a sibling"):
        target = ".main-real" if how == "run dir to a dot name" else "other"
        shutil.move(run, run.parent / target)
        os.symlink(target, run)
    elif how == "experiment dir":
        (s / "x").mkdir()
        shutil.move(s / "tiny", s / "x" / "tiny")
        os.symlink("x/tiny", s / "tiny")
    return s


LINKS = ["task file", "run dir to a dot name", "run dir to a sibling", "experiment dir"]


@pytest.mark.parametrize("how", LINKS)
def test_class13_links_that_stay_inside_the_store_are_read(tmp_path, how):
    store = _linked_store(tmp_path, how)
    for args in (["report", store], ["figures", store, "--out", tmp_path / "f"]):
        res = runner.invoke(app, [str(a) for a in args])
        assert res.exit_code == 0, (how, args, res.output)
    res = runner.invoke(app, ["report", str(store), "--format", "md", "--no-paper"])
    assert res.stdout.count("| Single task") == 1, res.stdout  # one task's rows, read once


# --- class 14: smaller -------------------------------------------------------------------------
SMALLER_CASES = {
    "like cycle": (lambda t: PARSER_CASES["like a cycle"](t), "cycle"),
    "schema_version 2.0": (lambda t: PARSER_CASES["schema_version 2.0"](t), "whole number"),
    "--max-bytes 0": (
        lambda t: ["export", _dataset(t), "--to", "npz", "--out", t / "e.npz", "--max-bytes", "0"],
        "positive number",
    ),
    "--max-bytes -1": (
        lambda t: ["export", _dataset(t), "--to", "npz", "--out", t / "e.npz", "--max-bytes", "-1"],
        "positive number",
    ),
    "vary 1 and 1.0": (lambda t: LATE_CASES["vary values 1 and 1.0"](t), "same number"),
    "compare FILE": (
        lambda t: ["compare", _dataset(t) / "world.json", "-m", "Single task"],
        "is a file, not a dataset directory",
    ),
    "eval FILE": (lambda t: ["eval", _file(t, "x.txt", "x")], "is a file"),
}


@pytest.mark.parametrize("case", list(SMALLER_CASES))
def test_class14_smaller_messages_say_what_is_wrong(tmp_path, case):
    args, fragment = SMALLER_CASES[case]
    check_clean_error(tmp_path, args(tmp_path), fragment)
