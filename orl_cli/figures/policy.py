"""A planned policy drawn: arrows on the grid, each learnable cell coloured by its value."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.planning.policy import Policy
from orl_cli.utils.atomic import check_writable
from orl_cli.world.terrains import ACTION_DELTAS
from orl_cli.world.worlds import World

from .common import cell_grid, plt, save_figure

FIGURE_SUFFIXES = (".png", ".pdf")


# --- drawing ----------------------------------------------------------------------------------
def check_figure_path(path: Path) -> Path:
    """Refuse a figure name matplotlib would not write as PNG or PDF (before any work)."""
    path = Path(path)
    if path.suffix not in FIGURE_SUFFIXES:
        raise OrlError(f"{path}: a policy figure must end in .png or .pdf")
    return check_writable(path)


def policy_figure(world: World, policy: Policy, title: str | None = None):
    """Arrows of the policy on the grid, each learnable cell coloured by its value.

    Cells without a policy (terminals, and in terrain worlds walls and teleports) are grey;
    those whose character is not the most common of them (e.g. the goal among the edge cells)
    are labelled with it, and S is marked.
    """
    grid = np.full(world.n_states, np.nan)
    grid[policy.states] = policy.values
    grid = grid.reshape(world.height, world.width)
    fig, ax = plt.subplots(figsize=(6.6, 6.2 * world.height / world.width))
    ax.set_facecolor("#7a7a7a")  # cells without a policy (NaN) show the background
    image = ax.imshow(np.ma.masked_invalid(grid), cmap="viridis", interpolation="nearest")
    fig.colorbar(image, ax=ax, shrink=0.8, label="value under the planning model")
    rows, cols = np.divmod(policy.states, world.width)  # drawing positions only
    deltas = np.asarray(ACTION_DELTAS, dtype=float)[policy.actions]
    ax.quiver(
        cols,
        rows,
        deltas[:, 1],
        -deltas[:, 0],
        pivot="middle",
        color="white",
        edgecolor="black",
        linewidth=0.4,
        scale=1.6,
        scale_units="xy",
        width=0.006,
    )
    _label_cells(ax, world, policy.start)
    cell_grid(ax, world, linewidth=0.5)
    ax.set_title(title or f"greedy policy, value from S {policy.start_value:.4f}", fontsize=10)
    return fig


def _label_cells(ax, world: World, start: int) -> None:
    """Label the cells without a policy (terminals, walls, teleports) by their character,
    except the most common one (the edge), and mark S."""
    idle = np.flatnonzero(world.learnable_index < 0)
    chars = world.cells[idle]
    if len(chars):
        kinds, counts = np.unique(chars, return_counts=True)
        common = kinds[np.argmax(counts)]
        for s in idle[chars != common]:
            r, c = divmod(int(s), world.width)
            ax.text(c, r, world.cells[s], ha="center", va="center", fontweight="bold")
    r, c = divmod(int(start), world.width)
    ax.text(
        c - 0.32, r - 0.3, "S", ha="center", va="center", fontsize=7, color="red", fontweight="bold"
    )


def draw_policy(path: Path, world: World, policy: Policy, title: str | None = None) -> Path:
    """Write the policy figure (PNG or PDF by the suffix, atomically, no dates inside)."""
    path = check_figure_path(path)
    return save_figure(policy_figure(world, policy, title), path)
