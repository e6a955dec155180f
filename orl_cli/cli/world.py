"""``orl world`` and ``orl gym``: show, make and import worlds (registered on ``app.app``)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer
from rich.text import Text

from orl_cli.errors import OrlError
from orl_cli.utils.limits import check_seed
from orl_cli.utils.plaintext import printable, printable_char

from .app import (
    FAIL_N_HELP,
    FAIL_S_HELP,
    GAMMA_HELP,
    WORLD_HELP,
    err,
    gym_app,
    out,
    user_errors,
    world_app,
    world_from_options,
    write_text,
)
from .io import busy, json_text

CELL_STYLE = {
    "#": "bold white on grey30",
    ".": "black on white",
    "~": "black on cyan",
    "S": "bold black on green",
    "G": "bold black on yellow",
}


def _cell_styles(world) -> dict[str, str]:
    if not world.is_terrain_world:
        return CELL_STYLE
    from orl_cli.figures.world import terrain_colours

    styles = {}
    for t, colour in zip(world.terrain_set, terrain_colours(world), strict=True):
        styles[t.char] = f"bold black on {colour}" if t.start else f"black on {colour}"
    return styles


def _render(world) -> Text:
    styles = _cell_styles(world)
    text = Text()
    for row in world.layout:
        for ch in row:
            text.append(f" {printable_char(ch)} ", style=styles[ch])
        text.append("\n")
    return text


def _legend(world) -> str:
    if not world.is_terrain_world:
        return "legend: grey edge, white normal, cyan slippery, S start, G goal"
    counts = world.terrain_counts()
    return "terrains: " + ", ".join(
        f"{printable_char(t.char)} {printable(t.name)} ({counts[t.name]})"
        for t in world.terrain_set
    )


@world_app.command("show")
@user_errors
def world_show(
    layout: Path | None = typer.Argument(None, help=WORLD_HELP, metavar="[WORLD]"),
    random_size: int | None = typer.Option(None, help="Show a seeded random KxK layout instead."),
    layout_seed: int = typer.Option(0, help="Seed of the random layout."),
    gamma: float | None = typer.Option(None, help=GAMMA_HELP),
    fail_slippery: float | None = typer.Option(None, help=FAIL_S_HELP),
    fail_normal: float | None = typer.Option(None, help=FAIL_N_HELP),
    png: Path | None = typer.Option(None, "--png", help="Also draw the world into this file."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of the map."),
):
    """Print a world's map, its terrains and the optimal value from S.

    \b
    Example: orl world show data/worlds/terrains-3.toml --png runs/terrains-3.png
    """
    from orl_cli.planning.metrics import optimal_value

    w = world_from_options(layout, random_size, layout_seed, gamma, fail_slippery, fail_normal)
    with busy(err, w, "planning the optimal policy"):
        best = optimal_value(w)
    if not hasattr(w, "width"):  # a tabular MDP: no map to draw
        return _show_mdp(w, best, png, as_json)
    info = {
        "name": w.name,
        "height": w.height,
        "width": w.width,
        "slippery_fraction": w.slippery_fraction,
        "terrains": w.terrain_counts(),
        "n_learnable_states": w.n_learnable,
        "optimal_value": best,
        "gamma": w.gamma,
        "fingerprint": w.fingerprint,
        "layout": list(w.layout),
    }
    if not w.is_terrain_world:
        del info["terrains"]
    if png is not None:
        from orl_cli.figures.common import save_figure
        from orl_cli.figures.world import world_figure

        save_figure(world_figure(w), png)
        err.print(f"wrote {png}", highlight=False)
    if as_json:
        print(json_text(info))
        return
    out.print(_render(w), end="")
    out.print(_legend(w), highlight=False, soft_wrap=True)
    kind = (
        f"{w.n_learnable} learnable states"
        if w.is_terrain_world
        else f"slippery fraction {w.slippery_fraction:.3f}"
    )
    out.print(
        f"size {w.height}x{w.width}, {kind}, gamma {w.gamma}, "
        f"optimal value {info['optimal_value']:.4f}"
    )


def _show_mdp(w, best: float, png, as_json: bool) -> None:
    if png is not None:
        raise OrlError("--png draws grid worlds; this world is a tabular MDP")
    info = {
        "name": w.name,
        "kind": "mdp",
        "n_states": w.n_states,
        "n_learnable_states": w.n_learnable,
        "actions": list(w.action_names),
        "outcomes": list(w.outcome_names),
        "start": w.start,
        "optimal_value": best,
        "gamma": w.gamma,
        "fingerprint": w.fingerprint,
    }
    if as_json:
        print(json_text(info))
        return
    out.print(
        Text(
            f"{w.name or 'MDP'}: {w.n_states} states ({w.n_learnable} learnable), "
            f"{w.n_actions} actions ({', '.join(w.action_names)}), {w.n_outcomes} outcome "
            f"classes ({'; '.join(w.outcome_names)}), start {w.start}, gamma {w.gamma}, "
            f"optimal value {best:.4f}"
        )
    )


@world_app.command("random")
@user_errors
def world_random(
    size: int = typer.Option(15, help="Grid size K (KxK, at least 5)."),
    seed: int = typer.Option(0, help="Layout seed."),
    slippery_fraction: float = typer.Option(0.3, help="Fraction of interior cells slippery."),
    out_file: Path | None = typer.Option(None, "--out", help="Write the layout file here."),
):
    """Make a seeded random layout and print it (or write it with --out).

    \b
    Example: orl world random --size 11 --seed 3 --out my_world.txt
    """
    from orl_cli.world.layouts import random_layout

    check_seed(seed, "--seed")
    rows = random_layout(size, seed, slippery_fraction)
    text = "\n".join(rows) + "\n"
    if out_file is None:
        sys.stdout.write(text)
        return
    write_text(out_file, text)
    err.print(f"wrote {out_file}")


def gym_kwargs(
    map_name: str | None, slippery: bool | None, desc: str | None = None, map_seed: int = 0
) -> dict:
    kwargs = {}
    if map_name is not None or desc is not None:
        from orl_cli.gym.importer import frozen_lake_map

        kwargs.update(frozen_lake_map(map_name, desc, map_seed))
    if slippery is not None:
        kwargs["is_slippery"] = slippery
    return kwargs


@gym_app.command("import")
@user_errors
def gym_import(
    env_id: str = typer.Argument(
        ...,
        help="FrozenLake-v1, CliffWalking-v1, Taxi-v4 or a MiniGrid static layout.",
        metavar="ENV",
    ),
    out_file: Path = typer.Option(
        ..., "--out", help="World file to write: TOML for the grids, JSON for Taxi, MiniGrid."
    ),
    map_name: str | None = typer.Option(
        None, help="FrozenLake: 4x4 or 8x8 (Gymnasium's maps), or NxN (a random map)."
    ),
    map_seed: int = typer.Option(
        0,
        help="FrozenLake: seed of an NxN random map; MiniGrid: the seed its layout is reset with.",
    ),
    desc: str | None = typer.Option(
        None, help="FrozenLake: the map's rows, e.g. SFFF,FHFH,FFFH,HFFG."
    ),
    slippery: bool | None = typer.Option(
        None, "--slippery/--no-slippery", help="The environment's is_slippery (default: its own)."
    ),
    gamma: float = typer.Option(0.99, help="Discount factor of the world."),
    start: int | None = typer.Option(
        None, help="Taxi: the start state values are given from (default: its first)."
    ),
    slip: float | None = typer.Option(
        None, help="MiniGrid: probability that a uniformly drawn action replaces the chosen one."
    ),
):
    """Build an orl world from a Gymnasium environment: a terrain world of a grid, a tabular
    MDP of Taxi (6 actions, outcome classes from its decoded state) or of a MiniGrid static
    layout (states (cell, direction), actions left/right/forward, optional --slip).

    Its true model is the environment's own P (every state, action, next state, probability,
    reward and end), so orl's values are value iteration on P.

    \b
    Example: orl gym import FrozenLake-v1 --map-name 8x8 --out runs/frozenlake8.toml
    """
    from orl_cli.gym.importer import world_from_gym
    from orl_cli.world.files import world_to_toml

    check_seed(map_seed, "--map-seed")
    kwargs = gym_kwargs(map_name, slippery, desc, map_seed)
    w = world_from_gym(env_id, gamma, start, slip, layout_seed=map_seed, **kwargs)
    if not hasattr(w, "width"):  # a tabular MDP: its tables as JSON
        if out_file.suffix.lower() != ".json":
            raise OrlError(f"--out {out_file}: {env_id} is no grid: write a .json world file")
        write_text(out_file, json.dumps(w.to_dict()))
        size = f"{w.n_states} states, {w.n_actions} actions, {w.n_outcomes} outcome classes"
    else:
        write_text(out_file, world_to_toml(w))
        size = f"{w.height}x{w.width}"
    err.print(Text(f"wrote {out_file} ({size}, {w.n_learnable} learnable states)"))
