"""``orl world`` and ``orl gym``: show, make and import worlds (registered on ``app.app``)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer
from rich.text import Text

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


def gym_kwargs(map_name: str | None, slippery: bool | None) -> dict:
    kwargs = {}
    if map_name is not None:
        kwargs["map_name"] = map_name
    if slippery is not None:
        kwargs["is_slippery"] = slippery
    return kwargs


@gym_app.command("import")
@user_errors
def gym_import(
    env_id: str = typer.Argument(..., help="FrozenLake-v1 or CliffWalking-v1.", metavar="ENV"),
    out_file: Path = typer.Option(..., "--out", help="World TOML file to write."),
    map_name: str | None = typer.Option(None, help="FrozenLake: its map (4x4, 8x8)."),
    slippery: bool | None = typer.Option(
        None, "--slippery/--no-slippery", help="The environment's is_slippery (default: its own)."
    ),
    gamma: float = typer.Option(0.99, help="Discount factor of the world."),
):
    """Build an orl terrain world from a Gymnasium grid environment.

    Its true model is the environment's own P (every state, action, next state, probability,
    reward and end), so orl's values are value iteration on P.

    \b
    Example: orl gym import FrozenLake-v1 --map-name 8x8 --out runs/frozenlake8.toml
    """
    from orl_cli.gym.importer import world_from_gym
    from orl_cli.world.files import world_to_toml

    w = world_from_gym(env_id, gamma=gamma, **gym_kwargs(map_name, slippery))
    write_text(out_file, world_to_toml(w))
    err.print(f"wrote {out_file} ({w.height}x{w.width}, {w.n_learnable} learnable states)")
