"""The Typer app of ``orl`` and what its commands share: the consoles, the error boundary
(``user_errors``), the world options, progress bars and help texts.

Library errors (``OrlError``) become one-line messages on stderr with exit status 2.
"""

from __future__ import annotations

import functools
import time
import warnings
from pathlib import Path

import typer
from rich.text import Text

from orl_cli.errors import OrlError, Terminated
from orl_cli.utils.limits import check_seed
from orl_cli.utils.plaintext import printable
from orl_cli.utils.signals import sigterm_raises
from orl_cli.version import __version__

from .io import PipeSafeConsole, PlainConsole, check_paths, quiet_stdout

app = typer.Typer(
    help="Observational RL: estimate transition models by sharing data between regions with "
    "similar observations, plan with them, and reproduce the paper's experiments.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # plain Click help: flags without types, paragraphs kept whole
)
world_app = typer.Typer(
    help="Show or make grid worlds.", no_args_is_help=True, rich_markup_mode=None
)
app.add_typer(world_app, name="world")
gym_app = typer.Typer(
    help="Gymnasium grid environments as orl worlds (needs orl[gym]).",
    no_args_is_help=True,
    rich_markup_mode=None,
)
app.add_typer(gym_app, name="gym")


# No console markup: every path, name and message is printed as the text it is ('runs[/x]')
out = PipeSafeConsole(markup=False)
err = PlainConsole(stderr=True, markup=False)


def labelled(label: str, style: str, text) -> Text:
    """``label`` in ``style`` then ``text`` as plain printable text (one line per message)."""
    return Text.assemble((label, style), " ", printable(text))


def warn(text) -> None:
    """One ``warning: ...`` line on stderr."""
    err.print(labelled("warning:", "yellow", text), highlight=False, soft_wrap=True)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Library warnings as one ``warning: ...`` line on stderr (no source line)."""
    warn(message)


def user_errors(fn):
    """Turn library errors into a one-line message and exit status 2 (no traceback), and
    library warnings into one-line ``warning:`` messages.

    The message is printed as plain text (no markup, no control characters: it may quote
    a file's data or path), and every path argument must be valid UTF-8 before the command
    runs (pyarrow cannot open other names).
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            check_paths(kwargs)
            with warnings.catch_warnings(), sigterm_raises():
                warnings.showwarning = _show_warning
                return fn(*args, **kwargs)
        except Terminated:  # SIGTERM outside a sweep (which reports its own): unwound, its
            err.print("terminated: nothing half-written is left", highlight=False)  # temp
            raise typer.Exit(143) from None  # files removed on the way
        except OrlError as exc:
            err.print(labelled("error:", "red", exc), highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
        except BrokenPipeError:  # the reader has all it wanted (orl run --list | head -1)
            quiet_stdout()

    return wrapper


def _version(value: bool):
    if value:
        print(f"orl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
):
    pass


def world_from_options(
    layout: Path | None,
    random_size: int | None,
    layout_seed: int,
    gamma: float | None,
    fail_slippery: float | None,
    fail_normal: float | None,
):
    from orl_cli.world.files import load_world
    from orl_cli.world.layouts import random_layout
    from orl_cli.world.worlds import World

    if layout is not None and random_size is not None:
        raise OrlError("give either a world file or --random-size, not both")
    check_seed(layout_seed, "--layout-seed")
    if random_size is not None:
        return World(
            random_layout(random_size, layout_seed),
            0.99 if gamma is None else gamma,
            0.8 if fail_slippery is None else fail_slippery,
            0.15 if fail_normal is None else fail_normal,
            name=f"random-{random_size}-{layout_seed}",
        )
    return load_world(layout, gamma, fail_slippery, fail_normal)


TRUTH_HELP = (
    "True model: a model file, 'world' (the dataset world's dynamics) or 'none' (unknown); "
    "default: the dataset's truth.parquet if any, else 'world'."
)
WORLD_HELP = (
    "World file: a layout (.txt), a world TOML or a world.json (default: the paper-like map)."
)
GAMMA_HELP = "Discount factor (default: the world file's, 0.99 for layouts)."
FAIL_S_HELP = "Failure probability on slippery cells (layouts; default 0.8)."
FAIL_N_HELP = "Failure probability on normal cells (layouts; default 0.15)."
REWARDS_HELP = (
    "Rewards to plan with: 'world' (the world's known rewards) or 'data' (estimated from the "
    "dataset's reward column; outcomes no transition entered keep the world's, and are counted)."
)


def rewards_option():
    return typer.Option("world", "--rewards", help=REWARDS_HELP, metavar="world|data")


def rewards_text(rewards) -> str:
    return "estimated from the data" if rewards is not None else "the world's"


def tick(progress, bar, t0):
    """One task finished: advance the bar and show the rate of this session's tasks."""
    progress.advance(bar)
    task = progress.tasks[bar]
    task.fields["done_here"] = task.fields.get("done_here", 0) + 1
    rate = task.fields["done_here"] / max(time.perf_counter() - t0, 1e-9)
    progress.update(bar, rate=f"{rate:.2f} tasks/s")


def progress_bar(quiet: bool, name: str, status: str = "{task.fields[rate]}", total=None, **fields):
    """A rich progress bar on stderr: name, bar, done/total, ``status`` (a format of the
    task's ``fields``), elapsed time and ETA."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    progress = Progress(
        TextColumn("{task.description}", markup=False),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(status, markup=False),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=err,
        disable=quiet,
        transient=False,
    )
    bar = progress.add_task(name, total=total, **(fields or {"rate": ""}))
    return progress, bar


def write_text(path: Path, text: str) -> None:
    from orl_cli.utils.atomic import write_text_atomic

    try:
        write_text_atomic(path, text)
    except OSError as exc:
        raise OrlError(f"cannot write {path}: {exc.strerror}") from None
