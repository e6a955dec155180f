"""The built wheel works outside the checkout: package data comes with it (importlib.resources).

The wheel is installed without dependencies into a fresh virtual environment in a temporary
directory; the test environment's own site-packages provide numpy, scipy, ... through a plain
path entry (which does not run the editable install's finder, so the wheel's orl_cli is used).
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _clean_env() -> dict:
    """The caller's environment without what would point the wheel's venv back at the
    checkout (a PYTHONPATH makes pip see the checkout's orl as installed, and orl_cli import
    from it)."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "ORL_EM")}


@pytest.fixture(scope="module")
def wheel_env(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q"]
        + ["-w", str(tmp / "dist"), str(ROOT)],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr
    (wheel,) = (tmp / "dist").glob("orl-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    purelib = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
        env=_clean_env(),
    ).stdout.strip()
    # dependencies from the test environment, as a path entry only (no .pth processing)
    Path(purelib, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q"]
        + [str(wheel)],
        check=True,
        capture_output=True,
        env=_clean_env(),
    )
    work = tmp / "elsewhere"
    work.mkdir()
    return wheel, venv, work


def _orl(venv: Path, work: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(venv / "bin" / "orl"), *args],
        cwd=work,
        capture_output=True,
        text=True,
        env=_clean_env(),
    )


def test_wheel_ships_the_package_data(wheel_env):
    wheel, _, _ = wheel_env
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in (
        "orl_cli/data/worlds/default.txt",
        "orl_cli/data/experiments/paper-2d.toml",
        "orl_cli/data/paper/published_tables.csv",
    ):
        assert name in names


def test_wheel_ships_the_compiled_em_loop(wheel_env):
    """The C extension is built into the wheel and the installed copy loads it (its own, not
    the checkout's)."""
    wheel, venv, work = wheel_env
    names = zipfile.ZipFile(wheel).namelist()
    assert [n for n in names if n.startswith("orl_cli/estimators/_emloop") and n.endswith(".so")]
    code = "from orl_cli.estimators import em_compiled as E; print(E._emloop.__file__)"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    out = subprocess.run(
        [str(venv / "bin" / "python"), "-c", code],
        cwd=work,
        capture_output=True,
        text=True,
        env=env,
    )
    assert out.returncode == 0 and str(venv) in out.stdout, out.stdout + out.stderr


def test_installed_wheel_runs_outside_the_checkout(wheel_env):
    _, venv, work = wheel_env
    where = subprocess.run(
        [str(venv / "bin" / "python"), "-c", "import orl_cli; print(orl_cli.__file__)"],
        cwd=work,
        capture_output=True,
        text=True,
        env=_clean_env(),
    )
    assert str(venv) in where.stdout, where.stdout + where.stderr
    shown = _orl(venv, work, "world", "show")
    assert shown.returncode == 0, shown.stderr
    assert "optimal value 0.7975" in shown.stdout
    listed = _orl(venv, work, "run", "--list")
    assert "paper-2d" in listed.stdout and "fig3a" in listed.stdout
    ran = _orl(venv, work, "run", "paper-2d", "--runs", "1", "--results", "store", "-q")
    assert ran.returncode == 0, ran.stderr
    rep = _orl(venv, work, "report", "store", "--format", "md")
    assert rep.returncode == 0, rep.stderr
    assert "Table 1" in rep.stdout and "(paper 1.686)" in rep.stdout
