"""What every figure shares: the Agg backend, the colours, dateless metadata, atomic saving,
the grid of cells and the legend under it."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from orl_cli.errors import OrlError  # noqa: E402
from orl_cli.utils.atomic import mkstemp_beside  # noqa: E402

FIG_FORMATS = ("png", "pdf")


N_COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown")


# metadata without dates, so the same inputs give the same files
PNG_META = {"Software": None}


PDF_META = {"Creator": None, "Producer": None, "CreationDate": None}


def save(fig, path: Path) -> Path:
    fmt = path.suffix.lstrip(".")
    try:  # a read-only file system refuses the temporary file already
        fd, tmp = mkstemp_beside(path)
    except OSError as exc:
        plt.close(fig)
        raise OrlError(f"cannot write {path}: {exc.strerror}") from None
    os.close(fd)
    try:
        fig.savefig(
            tmp,
            format=fmt,
            dpi=150,
            bbox_inches="tight",
            metadata=PNG_META if fmt == "png" else PDF_META,
        )
        os.replace(tmp, path)
    except OSError as exc:
        raise OrlError(f"cannot write {path}: {exc.strerror}") from None
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def save_figure(fig, path: Path) -> Path:
    """Write a figure atomically in the format of the file's suffix (png or pdf)."""
    path = Path(path)
    if path.suffix.lstrip(".") not in FIG_FORMATS:
        plt.close(fig)
        raise OrlError(f"{path}: give a .png or .pdf file name")
    return save(fig, path)


def cell_grid(ax, world, linewidth: float = 0.6) -> None:
    """Thin lines between the cells of ``world`` and no ticks."""
    ax.set_xticks(np.arange(-0.5, world.width, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, world.height, 1), minor=True)
    ax.grid(which="minor", color="#b0b0b0", linewidth=linewidth)
    ax.tick_params(which="both", bottom=False, left=False, labelbottom=False, labelleft=False)


def legend_below(ax, handles, ncol: int) -> None:
    """A frameless legend of cell kinds under the grid."""
    ax.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.02),
        ncol=ncol,
        fontsize=8,
        frameon=False,
    )
