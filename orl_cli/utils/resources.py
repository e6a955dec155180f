"""The package's own data (layouts, experiment specs, the published tables), found through
``importlib.resources`` so that an installed wheel works wherever it lives.

The files live in ``orl_cli/data/``; the checkout's top-level ``data`` is a link to it.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def data_path(*parts: str) -> Path:
    """A file or directory under ``orl_cli/data``.

    Wheels and editable installs unpack the package onto disk, so the resource is a real
    path (``Path`` is what the readers and error messages use).
    """
    return Path(str(files("orl_cli").joinpath("data", *parts)))
