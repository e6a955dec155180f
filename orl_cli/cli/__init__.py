"""The ``orl`` command line: a thin layer over the library (no math here), and the only room
that imports typer; nothing imports it.

``app.py`` holds the app and what every command shares; the commands live by concept in
``world.py`` (world, gym), ``models.py`` (data, fit, eval, plan, export, compare),
``sweeps.py`` (run, results, report, figures) and ``learn.py`` (learn). They register on the
app as they are imported, in the order of ``orl --help``.
"""

# isort: skip_file
from __future__ import annotations

from .app import app
from .io import run_console_script

# the commands register on app as they load: this order is the order of orl --help
from . import world  # noqa: F401
from . import models  # noqa: F401
from . import sweeps  # noqa: F401
from . import learn  # noqa: F401

__all__ = ["app", "main"]


def main():
    """The ``orl`` console script (see ``io.run_console_script``)."""
    run_console_script(app)
