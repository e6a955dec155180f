"""A planned policy drawn: arrows on the grid, each learnable cell coloured by the policy's
value under the model it was planned on and, beside it where a truth is known, by its true
value (the same policy evaluated exactly on the true model), both on one colour scale, so
that the reader sees where the model is wrong about its own plan.

The cells show why the policy routes where it does: cells without a policy (edges, holes, the
goal, walls, teleports) in their terrain's colour, labelled by their character except the edge
cells of the outer ring; learnable cells of a terrain other than the most common one
(slippery cells, a terrain world's ice or mud) marked in a corner with their terrain's
colour; a legend names each terrain and what it does. ``policy_panels`` gives the numbers
drawn.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.colors import ListedColormap, Normalize, to_rgb
from matplotlib.patches import Patch, Rectangle

from orl_cli.errors import OrlError
from orl_cli.planning.policy import Policy, policy_values_on
from orl_cli.utils.atomic import check_writable
from orl_cli.world.terrains import ACTION_DELTAS
from orl_cli.world.worlds import World

from .common import cell_grid, plt, save_figure
from .world import terrain_colours, terrain_label

FIGURE_SUFFIXES = (".png", ".pdf")
MARK = 0.34  # side of a terrain's corner mark, in cells


# --- what is drawn ----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PolicyPanels:
    """The numbers of a policy figure: (height, width) grids of the cells, NaN where a cell
    has no policy.

    Attributes
    ----------
    model : ndarray
        The policy's value under the model it was planned on (``policy.values``).
    truth : ndarray or None
        Its exact value on the true model, with the world's rewards; None: no truth known.
    model_start, true_start : float, float or None
        The same from S.
    optimal : float or None
        The true model's optimal value from S.
    terrain : ndarray of int
        The terrain number of every cell (``world.terrain_of``).
    marked : ndarray of bool
        Learnable cells of a terrain other than ``plain`` (and not S): they carry a mark.
    plain : int
        The most common terrain of the learnable cells, unmarked.
    """

    model: np.ndarray
    truth: np.ndarray | None
    model_start: float
    true_start: float | None
    optimal: float | None
    terrain: np.ndarray
    marked: np.ndarray
    plain: int


def policy_panels(world: World, policy: Policy, truth: np.ndarray | None = None) -> PolicyPanels:
    """The panels of ``policy`` on ``world``; ``truth``: the true model's outcome
    probabilities (n_learnable, A, K), or None where none is known."""
    from orl_cli.planning.metrics import optimal_value

    check_drawable(world)
    true_values = optimal = None
    if truth is not None:
        true_values = policy_values_on(world, truth, policy)
        optimal = optimal_value(world, truth=truth)
    at_start = np.searchsorted(policy.states, policy.start)
    plain, marked = _terrain_marks(world)
    shape = (world.height, world.width)
    return PolicyPanels(
        model=_grid(world, policy.states, policy.values),
        truth=None if true_values is None else _grid(world, policy.states, true_values),
        model_start=float(policy.values[at_start]),
        true_start=None if true_values is None else float(true_values[at_start]),
        optimal=optimal,
        terrain=world.terrain_of.reshape(shape),
        marked=marked.reshape(shape),
        plain=plain,
    )


def check_drawable(world) -> None:
    """Refuse a world without a grid (a tabular MDP: Taxi, a CSV log's states)."""
    if not isinstance(world, World):
        raise OrlError(
            f"a policy figure draws a grid, and {world.name or 'this world'} is a tabular MDP "
            "without one: leave out --png"
        )


def _grid(world: World, states, values) -> np.ndarray:
    grid = np.full(world.n_states, np.nan)
    grid[states] = values
    return grid.reshape(world.height, world.width)


def _terrain_marks(world: World) -> tuple[int, np.ndarray]:
    """The most common terrain of the learnable cells other than the start's (S is marked
    anyway), and the learnable cells of the others."""
    kinds = world.terrain_of[world.learnable_states]
    start = np.array([t.start for t in world.terrain_set])
    counts = np.bincount(kinds[~start[kinds]], minlength=len(world.terrain_set))
    plain = int(np.argmax(counts)) if counts.any() else int(kinds[0])
    marked = np.zeros(world.n_states, dtype=bool)
    marked[world.learnable_states] = (kinds != plain) & ~start[kinds]
    return plain, marked


# --- drawing ----------------------------------------------------------------------------------
def check_figure_path(path: Path) -> Path:
    """Refuse a figure name matplotlib would not write as PNG or PDF (before any work)."""
    path = Path(path)
    if path.suffix not in FIGURE_SUFFIXES:
        raise OrlError(f"{path}: a policy figure must end in .png or .pdf")
    return check_writable(path)


def policy_figure(world: World, policy: Policy, title: str | None = None, truth=None):
    """The policy's arrows over its value under the planning model and, with ``truth``
    (the true model's outcome probabilities), beside it over its true value; without one the
    title says that only the model's value is drawn."""
    p = policy_panels(world, policy, truth)
    grids = [(p.model, f"value under the planning model: from S {p.model_start:.4f}")]
    if p.truth is not None:
        text = f"true value of this policy: from S {p.true_start:.4f} (optimal {p.optimal:.4f})"
        grids.append((p.truth, text))
    height = 6.2 * world.height / world.width
    fig, axes = plt.subplots(
        1, len(grids), figsize=(6.6 * len(grids), height + 1.2), squeeze=False, layout="constrained"
    )
    norm = _one_scale([g for g, _ in grids])
    for ax, (grid, text) in zip(axes[0], grids, strict=True):
        image = _panel(ax, world, policy, p, grid, norm)
        ax.set_title(text, fontsize=9)
    label = "value of the policy" + (" (one scale for both)" if len(grids) > 1 else "")
    fig.colorbar(image, ax=list(axes[0]), shrink=0.8, label=label)
    _legend(fig, world, p)
    head = title or f"greedy policy, value from S {policy.start_value:.4f} under the model"
    if p.truth is None:
        head += "\nno true model known: only the policy's value under the model is drawn"
    fig.suptitle(head, fontsize=10)
    return fig


def _one_scale(grids) -> Normalize:
    values = np.concatenate([g[np.isfinite(g)] for g in grids])
    return Normalize(float(values.min()), float(values.max()))


def _panel(ax, world: World, policy: Policy, p: PolicyPanels, grid, norm):
    """One panel: the terrains under the cells without a policy, the values, the terrain
    marks, the arrows, the labels; returns the value image (for the colour bar)."""
    colours = terrain_colours(world)
    cmap = ListedColormap(colours)
    ax.imshow(p.terrain, cmap=cmap, vmin=-0.5, vmax=len(colours) - 0.5, interpolation="nearest")
    image = ax.imshow(
        np.ma.masked_invalid(grid), cmap="viridis", norm=norm, interpolation="nearest"
    )
    rows, cols = np.nonzero(p.marked)
    # the bottom-right corner: the arrows run through the middle, S sits top-left
    corners = zip(cols + 0.5 - MARK, rows + 0.5 - MARK, strict=True)
    marks = [Rectangle(xy, MARK, MARK) for xy in corners]
    if marks:
        face = [colours[k] for k in p.terrain[rows, cols]]
        ax.add_collection(PatchCollection(marks, facecolor=face, edgecolor="black", lw=0.4))
    _arrows(ax, world, policy)
    _label_cells(ax, world, policy.start)
    cell_grid(ax, world, linewidth=0.5)
    return image


def _arrows(ax, world: World, policy: Policy) -> None:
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


def _legend(fig, world: World, p: PolicyPanels) -> None:
    """Every terrain drawn, in its colour, named with what it does; the plain one is the
    unmarked learnable cells. A start terrain one stands on is drawn as S only."""
    colours = terrain_colours(world)
    handles = []
    for k in np.unique(p.terrain).tolist():
        t = world.terrain_set[k]
        if t.start and k != p.plain and world.tables.standable[k]:
            continue
        text = terrain_label(t)
        if k == p.plain:
            text += ": the unmarked cells"
        elif np.any(p.marked & (p.terrain == k)):
            text += ": the corner mark"
        handles.append(Patch(facecolor=colours[k], edgecolor="grey", label=text))
    fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=8, frameon=False)


def _label_cells(ax, world: World, start: int) -> None:
    """Label the cells without a policy (terminals such as holes and the goal, walls,
    teleports) by their character, in white on a dark terrain, except the character that
    fills most of the outer ring (the edge: plain to see), and mark S."""
    colours = terrain_colours(world)
    idle = np.flatnonzero(world.learnable_index < 0)
    rows, cols = np.divmod(idle, world.width)
    ring = (rows == 0) | (cols == 0) | (rows == world.height - 1) | (cols == world.width - 1)
    chars = world.cells[idle]
    if ring.any():  # an edge is a character along most of the ring (not FrozenLake's G)
        kinds, counts = np.unique(chars[ring], return_counts=True)
        edge = counts.max() > (world.height + world.width - 2)
        ring &= (chars == kinds[np.argmax(counts)]) & edge
    for s, r, c in zip(idle[~ring], rows[~ring], cols[~ring], strict=True):
        dark = sum(to_rgb(colours[world.terrain_of[s]])) < 1.5
        colour = "white" if dark else "black"
        ax.text(c, r, world.cells[s], ha="center", va="center", fontweight="bold", color=colour)
    r, c = divmod(int(start), world.width)
    ax.text(
        c - 0.32, r - 0.3, "S", ha="center", va="center", fontsize=7, color="red", fontweight="bold"
    )


def draw_policy(
    path: Path, world: World, policy: Policy, title: str | None = None, truth=None
) -> Path:
    """Write the policy figure (PNG or PDF by the suffix, atomically, no dates inside);
    ``truth``: the true model, to draw the policy's true value beside the model's."""
    path = check_figure_path(path)
    return save_figure(policy_figure(world, policy, title, truth), path)
