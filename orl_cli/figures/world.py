"""Figures of a world: Figure 1 (the cells, S and G; a terrain world's terrains) and Figure 2
(a seeded draw of the 2-D observations, by class)."""

from __future__ import annotations

import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.patches import Patch

from .common import cell_grid, legend_below, plt

CELL_COLOURS = {"edge": "#5a5a5a", "normal": "#ffffff", "slippery": "#7fb8e6"}


PALETTE = ("#e8f5d0", "#9fd8f0", "#b08a5a", "#f2b6c6", "#c8b6f2", "#f6e7a1", "#a7e3c3")


def world_figure(world):
    """Figure 1: edge / normal / slippery cells, S and G marked, with a legend (a terrain
    world: its terrains, each in its colour)."""
    if world.is_terrain_world:
        return terrain_figure(world)
    kinds = np.zeros((world.height, world.width), dtype=int)
    for r, row in enumerate(world.layout):
        for c, ch in enumerate(row):
            kinds[r, c] = 0 if ch == "#" else 2 if ch == "~" else 1
    cmap = ListedColormap([CELL_COLOURS["edge"], CELL_COLOURS["normal"], CELL_COLOURS["slippery"]])
    fig, ax = plt.subplots(figsize=(6.2, 6.2 * world.height / world.width))
    ax.imshow(kinds, cmap=cmap, vmin=0, vmax=2, interpolation="nearest")
    cell_grid(ax, world)
    for state, label in ((world.start, "S"), (world.goal, "G")):
        r, c = divmod(state, world.width)
        ax.text(c, r, label, ha="center", va="center", fontsize=14, fontweight="bold")
    f_s, f_n = world.fail_slippery, world.fail_normal
    handles = [
        Patch(facecolor=CELL_COLOURS["edge"], edgecolor="grey", label="edge (reward -1, reset)"),
        Patch(
            facecolor=CELL_COLOURS["normal"], edgecolor="grey", label=f"non-slippery (fail {f_n:g})"
        ),
        Patch(
            facecolor=CELL_COLOURS["slippery"], edgecolor="grey", label=f"slippery (fail {f_s:g})"
        ),
    ]
    legend_below(ax, handles, ncol=3)
    ax.set_title(
        f"Figure 1: {world.height}x{world.width} slippery grid world\n"
        "robot starts at S and must reach the goal G (+1)",
        fontsize=11,
    )
    return fig


def terrain_colours(world) -> list[str]:
    """One colour per terrain: its own, else the next of a fixed palette."""
    spare = iter(PALETTE * 4)
    return [t.colour or next(spare) for t in world.terrain_set]


def terrain_label(t) -> str:
    """A terrain named with what it does (ends, bounces, teleports, or its moves)."""
    if t.terminal:
        return f"{t.name} (ends, reward {t.reward:g})"
    if t.blocking:
        return f"{t.name} (wall: bounces)"
    if t.teleport:
        return f"{t.name} (reward {t.reward:g}, back to {t.teleport})"
    from orl_cli.world.terrains import relative_moves

    moves = ", ".join(f"{k} {p:.2g}" for k, p in relative_moves(t.moves).items())
    extra = f", reward {t.reward:g}" if t.reward else ""
    return f"{t.name} ({moves}{extra})"


def terrain_figure(world):
    """A terrain world: every cell in its terrain's colour, the start marked S, ends by
    their reward sign, a legend naming each terrain and its dynamics."""
    colours = terrain_colours(world)
    grid = world.terrain_of.reshape(world.height, world.width)
    size = 6.2 * max(1.0, world.width / 15) if world.width <= 60 else 14.0
    fig, ax = plt.subplots(figsize=(size, size * world.height / world.width + 0.8))
    ax.imshow(
        grid,
        cmap=ListedColormap(colours),
        vmin=-0.5,
        vmax=len(colours) - 0.5,
        interpolation="nearest",
    )
    if world.width <= 60 and world.height <= 60:
        cell_grid(ax, world)
        r, c = divmod(world.start, world.width)
        ax.text(c, r, "S", ha="center", va="center", fontsize=12, fontweight="bold")
    else:
        ax.tick_params(which="both", bottom=False, left=False, labelbottom=False, labelleft=False)
    used = set(np.unique(world.terrain_of).tolist())
    handles = [
        Patch(facecolor=colours[i], edgecolor="grey", label=terrain_label(t))
        for i, t in enumerate(world.terrain_set)
        if i in used
    ]
    legend_below(ax, handles, ncol=2)
    name = world.name or "terrain world"
    ax.set_title(f"{name}: {world.height}x{world.width}, {len(used)} terrains", fontsize=11)
    return fig


def observations_figure(world, seed: int = 0, classes=None):
    """Figure 2: one seeded draw of the 2-D observations of every region, by class
    (``classes``: the Gaussian classes of a spec, default the world's)."""
    from orl_cli.datasets.dataset import sample_dataset

    ds = sample_dataset(world, 0, seed, obs_dim=2, classes=classes)
    cls = ds.regions.region_class(world)
    obs = ds.observations
    fig, ax = plt.subplots(figsize=(6, 5))
    if world.is_terrain_world:
        return _terrain_observations(world, obs, cls, seed, fig, ax)
    normal, slip = obs[cls == 0], obs[cls == 1]
    ax.scatter(
        normal[:, 0],
        normal[:, 1],
        marker="o",
        facecolors="none",
        edgecolors="tab:blue",
        label=f"non-slippery states ({len(normal)})",
    )
    ax.scatter(
        slip[:, 0],
        slip[:, 1],
        marker="x",
        color="tab:green",
        label=f"slippery states ({len(slip)})",
    )
    ax.set_xlabel("water level (measured)")
    ax.set_ylabel("loose gravel (measured)")
    ax.legend(loc="upper left")
    ax.grid(alpha=0.3)
    ax.set_title(
        f"Figure 2: 2-D observations of the {len(obs)} observed regions "
        f"(one per state), seed {seed}",
        fontsize=10,
    )
    return fig


def _terrain_observations(world, obs, cls, seed, fig, ax):
    """Figure 2 of a terrain world: one colour per observation class, named by its terrains."""
    colours = terrain_colours(world)
    for c in np.unique(cls):
        members = [i for i, t in enumerate(world.terrain_set) if world.tables.obs_class[i] == c]
        name = "/".join(world.terrain_set[i].name for i in members)
        pts = obs[cls == c]
        ax.scatter(
            pts[:, 0],
            pts[:, 1],
            color=colours[members[0]],
            edgecolors="black",
            linewidths=0.4,
            label=f"{name} ({len(pts)})",
        )
    ax.set_xlabel("observation dimension 1")
    ax.set_ylabel("observation dimension 2")
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    ax.set_title(f"2-D observations of the {len(obs)} regions of {world.name}, seed {seed}")
    return fig
