"""The CLI's side of the terminal: what a user's input and output channels need besides the
commands (issue 10): path options checked before a command runs, a console that takes a
closed pipe calmly, a spinner for long steps on big worlds, and the end of the process.

Data read from files is printed as plain text everywhere (``plaintext.printable``); these
helpers keep the commands in ``app.py`` free of such plumbing.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from pathlib import Path

from rich.console import Console
from rich.text import Text

from orl_cli.errors import OrlError
from orl_cli.utils.plaintext import is_utf8, printable, printable_lines

BUSY_STATES = 20_000  # worlds from this size plan for seconds or more: show that work goes on
# from this size a step takes minutes (1000x1000: policy iteration > 500 s): where no spinner
# can show (a log file), one line says so before the work starts
NOTICE_STATES = 250_000


def json_text(obj) -> str:
    """``obj`` as JSON text (indent 2): JSON has no NaN, so a NaN float is null."""
    import json
    import math

    def clean(x):
        if isinstance(x, float) and math.isnan(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [clean(v) for v in x]
        return x

    return json.dumps(clean(obj), indent=2)


class PlainConsole(Console):
    """rich's Console printing every string as plain text: whatever a message holds (a path,
    a terrain's name from a world file), no control or bidi character reaches the terminal
    (``plaintext.printable``, the function the store readers use); rich objects (tables,
    ``Text``) are built from printable text where they are made."""

    def print(self, *objects, **kwargs) -> None:
        objects = tuple(printable_lines(o) if isinstance(o, str) else o for o in objects)
        if all(isinstance(o, str | Text) for o in objects):
            # a message is one line however long its path: rich would break it at the
            # console's width (80 columns when not a terminal), in the middle of the path
            kwargs.setdefault("soft_wrap", True)
        super().print(*objects, **kwargs)


class PipeSafeConsole(PlainConsole):
    """A PlainConsole, but a reader that closes the pipe early is not a failure: rich's
    default exits 1 (``orl run --list | head -1``), this exits 0."""

    def on_broken_pipe(self) -> None:
        self.quiet = True
        quiet_stdout()


def check_paths(kwargs: dict) -> None:
    """Refuse a path option whose name is not valid UTF-8 (e.g. a byte 0xff in --out)."""
    for name, value in kwargs.items():
        for path in value if isinstance(value, list | tuple) else [value]:
            if isinstance(path, Path) and not is_utf8(str(path)):
                option = "--" + name.removesuffix("_file").removesuffix("_dir").replace("_", "-")
                raise OrlError(
                    f"{option} {printable(path)}: the path is not valid UTF-8; rename it or "
                    "choose another"
                )
            if isinstance(path, Path):
                _check_name_lengths(path, name)


def _check_name_lengths(path: Path, name: str) -> None:
    """Every component of ``path`` within NAME_MAX bytes (else no file system takes it)."""
    from orl_cli.utils.atomic import NAME_MAX

    for part in path.parts:
        size = len(os.fsencode(part))
        if size > NAME_MAX:
            option = "--" + name.removesuffix("_file").removesuffix("_dir").replace("_", "-")
            raise OrlError(
                f"{option}: the name {printable(part[:40])}... has {size} bytes, more than a "
                f"file name may have ({NAME_MAX}): give a shorter name"
            )


def path_option(text: str, option: str) -> Path:
    """A path given as a string option, with the checks ``check_paths`` gives Path options."""
    check_paths({option.lstrip("-"): Path(text)})
    return Path(text)


def busy(console: Console, world, what: str):
    """A spinner with the elapsed time on ``console`` while a long step runs on a big world
    (on a terminal only; elsewhere one line first on a world of NOTICE_STATES or more)."""
    if world.n_states < BUSY_STATES or not console.is_terminal:
        if world.n_states >= NOTICE_STATES:
            console.print(
                f"{what} ({world.n_states:,} states): a large world, this can take many minutes",
                markup=False,
                highlight=False,
            )
        return contextlib.nullcontext()
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    progress = Progress(
        SpinnerColumn(),
        TextColumn("{task.description}"),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    )
    progress.add_task(f"{what} ({world.n_states:,} states)", total=None)
    return progress


def run_console_script(app) -> None:
    """Run the Typer app as the ``orl`` script: a reader that closes the pipe early ends the
    command quietly with status 0, and a SIGTERM outside a sweep (which stops as on Ctrl-C)
    ends the process at once with 143: the baseline handler is set before the command runs,
    so no moment is left in which the default handler kills the process with -15."""
    exit_on_sigterm()
    try:
        app()
    except BrokenPipeError:
        quiet_stdout()
    except SystemExit as exc:
        exit_on_sigterm()
        if exc.code not in (None, 0):
            raise
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            quiet_stdout()
        raise


def exit_on_sigterm() -> None:
    """The command is over (results stored): a SIGTERM now ends the process at once, 143,
    rather than killing it in the middle of the interpreter's clean-up."""
    signal.signal(signal.SIGTERM, lambda signum, frame: os._exit(128 + signum))


def quiet_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's own flush at exit cannot fail again,
    and exit 0."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
    sys.exit(0)
