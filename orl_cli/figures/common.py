"""What every figure shares: the Agg backend, the colours (one per method across every
figure), the confidence band of a mean, dateless metadata, atomic saving, the grid of cells
and the legend under it."""

from __future__ import annotations

import os
import zlib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from orl_cli.errors import OrlError  # noqa: E402
from orl_cli.utils.atomic import mkstemp_beside  # noqa: E402

FIG_FORMATS = ("png", "pdf")


N_COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown")

# one colour per method in every figure (a method is the same colour in the online curves,
# the figures against N and the calibration); other labels get a fixed one by their name
METHOD_COLOURS = {
    "Single task": "tab:gray",
    "Comp(1)": "tab:brown",
    "Comp(2)": "tab:purple",
    "Comp(3)": "tab:pink",
    "Comp(CV)": "tab:red",
    "Comp-post(2)": "tab:orange",
    "Comp-post(CV)": "tab:orange",
    "Sim(fixed)": "tab:cyan",
    "Sim(CV)": "tab:blue",
    "True model": "black",
}
SPARE_COLOURS = ("tab:olive", "tab:green", "#7570b3", "#d95f02", "#1b9e77", "#e7298a")


def method_colour(label: str) -> str:
    """The colour of a method label, the same in every figure."""
    if label in METHOD_COLOURS:
        return METHOD_COLOURS[label]
    return SPARE_COLOURS[zlib.crc32(str(label).encode()) % len(SPARE_COLOURS)]


def mean_band(std, count, level: float = 0.95) -> np.ndarray:
    """Half-width of the ``level`` confidence interval of a mean over ``count`` runs,
    t_{(1 + level) / 2, count - 1} * std / sqrt(count) (0 where count < 2).

    The t quantile is ``scipy.special.stdtrit``, what ``scipy.stats.t.ppf`` computes (the
    same numbers; importing scipy.stats takes about 0.7 s more)."""
    from scipy.special import stdtrit

    std, count = np.asarray(std, dtype=float), np.asarray(count, dtype=float)
    ok = count >= 2
    t = stdtrit(np.where(ok, count - 1, 1), (1 + level) / 2)
    return np.where(ok, t * np.nan_to_num(std) / np.sqrt(np.where(ok, count, 1)), 0.0)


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
