"""World files: a layout (.txt), a world TOML (terrain worlds) or a dataset's ``world.json``,
read into a ``World`` and written back (``world_to_toml``)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.utils.limits import is_int
from orl_cli.utils.plaintext import printable
from orl_cli.utils.resources import data_path
from orl_cli.utils.textfiles import loads_json, loads_toml

from .layouts import read_layout, read_text, validate_layout, validate_terrain_layout
from .mdp import TabularWorld, mdp_from_dict
from .terrains import parse_terrains
from .worlds import WORLD_SCHEMA_VERSION, World


def load_world(
    path: str | Path | None = None,
    gamma: float | None = None,
    fail_slippery: float | None = None,
    fail_normal: float | None = None,
) -> World:
    """World from a layout, world TOML or ``world.json`` file (default: the paper-like map).

    ``gamma`` (and for the paper's two-kind worlds the failure probabilities) override the
    file's; None keeps them (layouts: 0.99, 0.8, 0.15).
    """
    path = Path(path) if path is not None else DEFAULT_LAYOUT
    if is_world_file(path):
        world = read_world_file(path)
        if isinstance(world, TabularWorld):
            if fail_slippery is not None or fail_normal is not None:
                raise OrlError(f"{path}: failure probabilities are for the paper's layouts")
            return world if gamma is None else replace(world, gamma=gamma)
        if world.is_terrain_world:
            if fail_slippery is not None or fail_normal is not None:
                raise OrlError(
                    f"{path}: failure probabilities are for the paper's two-kind layouts; a "
                    "terrain world's moves are set in its file"
                )
            if gamma is None:
                return world
            return _world(str(path), world.layout, **_with_gamma(world, gamma))
        return replace(
            world,
            gamma=world.gamma if gamma is None else gamma,
            fail_slippery=world.fail_slippery if fail_slippery is None else fail_slippery,
            fail_normal=world.fail_normal if fail_normal is None else fail_normal,
        )
    return World(
        read_layout(path),
        0.99 if gamma is None else gamma,
        0.8 if fail_slippery is None else fail_slippery,
        0.15 if fail_normal is None else fail_normal,
        name=path.stem,
    )


def _with_gamma(world: World, gamma: float) -> dict:
    return {"gamma": gamma, "terrains": world.terrains, "source": world.source, "name": world.name}


# "dataset_id": a dataset's world.json names its dataset (datasets.py); not the world's
WORLD_KEYS = {
    *("schema_version", "name", "layout", "gamma", "terrains", "source", "description"),
    "dataset_id",
}


LEGACY_KEYS = {"schema_version", "layout", "gamma", "fail_slippery", "fail_normal", "dataset_id"}


def world_from_dict(d: dict, source: str = "world.json", text_layout: bool = False) -> World:
    """World from the JSON form written by ``World.to_dict`` (or a world TOML's table, whose
    layout may be one multi-line string: ``text_layout``); a tabular MDP's (``"kind":
    "mdp"``, ``mdp.TabularWorld``) as that."""
    if isinstance(d, dict) and d.get("kind") == "mdp":
        return mdp_from_dict({k: v for k, v in d.items() if k != "dataset_id"}, source)
    if not isinstance(d, dict) or "layout" not in d:
        raise OrlError(f"{source}: missing key 'layout' (a list of row strings)")
    version = d.get("schema_version", 1)
    if not is_int(version) or isinstance(version, float) or version < 1:
        raise OrlError(
            f"{source}: schema_version must be a whole number from 1 to {WORLD_SCHEMA_VERSION} "
            f"(written without a decimal point), not {printable(repr(version))[:40]}"
        )
    if version > WORLD_SCHEMA_VERSION:
        raise OrlError(
            f"{source}: schema_version {version!r} is not one this orl reads "
            f"(1..{WORLD_SCHEMA_VERSION}): upgrade orl"
        )
    layout = d["layout"]
    if text_layout and isinstance(layout, str):  # a TOML multi-line string
        layout = [r.strip() for r in layout.splitlines() if r.strip()]
    if not isinstance(layout, list) or not all(isinstance(r, str) for r in layout):
        raise OrlError(f"{source}: 'layout' must be a list of row strings")
    if "terrains" not in d:
        unknown = sorted(set(d) - LEGACY_KEYS)
        if unknown:
            raise OrlError(f"{source}: unknown key(s) {', '.join(unknown)}")
        validate_layout(layout, source=source)
        return _world(
            source, tuple(layout), **_numbers(d, source, ("fail_slippery", "fail_normal"))
        )
    unknown = sorted(set(d) - WORLD_KEYS)
    if unknown:
        raise OrlError(
            f"{source}: unknown key(s) {', '.join(unknown)}; valid: {', '.join(WORLD_KEYS)}"
        )
    terrains = parse_terrains(d["terrains"], source)
    validate_terrain_layout(layout, terrains, source=source)
    origin = d.get("source")
    if origin is not None and not isinstance(origin, dict):
        raise OrlError(f"{source}: 'source' must be a table")
    name = d.get("name", "")
    if not isinstance(name, str):
        raise OrlError(f"{source}: 'name' must be a string")
    return _world(
        source,
        tuple(layout),
        terrains=terrains,
        source=json.dumps(origin, sort_keys=True) if origin else "",
        name=name,
        **_numbers(d, source, ()),
    )


def _numbers(d: dict, source: str, keys: tuple[str, ...]) -> dict:
    defaults = {"gamma": 0.99, "fail_slippery": 0.8, "fail_normal": 0.15}
    out = {}
    for key in ("gamma", *keys):
        v = d.get(key, defaults[key])
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise OrlError(f"{source}: '{key}' must be a number, not {v!r}")
        out[key] = float(v)
    return out


def _world(where: str, layout, **kwargs) -> World:
    try:
        return World(layout, **kwargs)
    except OrlError as exc:
        raise OrlError(f"{where}: {exc}") from None


def read_world_file(path: str | Path) -> World:
    """A world TOML (terrains) or JSON (``world.json``) file."""
    path = Path(path)
    if path.is_dir():
        raise OrlError(f"{path} is a directory: give a world file (.toml, .json or a layout)")
    text = read_text(path, "world file")
    d = loads_toml(text, path) if path.suffix.lower() == ".toml" else loads_json(text, path)
    world = world_from_dict(d, source=str(path), text_layout=path.suffix.lower() == ".toml")
    return replace(world, name=world.name or path.stem)


def is_world_file(path: str | Path) -> bool:
    """A TOML or JSON world (anything else is read as a layout text file)."""
    return Path(path).suffix.lower() in (".toml", ".json")


# --- writing world TOML ---------------------------------------------------------------------
def world_to_toml(world: World) -> str:
    """The world as a world TOML file (docs/formats.md), read back by ``load_world``."""
    d = world.to_dict()
    lines = [f"schema_version = {d['schema_version']}"]
    if world.name:
        lines.append(f"name = {_toml_value(world.name)}")
    lines.append(f"gamma = {_toml_value(world.gamma)}")
    lines.append('layout = """\n' + "\n".join(world.layout) + '\n"""')
    for key in ("fail_slippery", "fail_normal"):
        if key in d:
            lines.append(f"{key} = {_toml_value(d[key])}")
    if "source" in d:
        lines += ["", "[source]"]
        lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in d["source"].items()]
    for t in d.get("terrains", []):
        lines += ["", f"[terrains.{_toml_key(t['name'])}]"]
        lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in t.items() if k != "name"]
    return "\n".join(lines) + "\n"


def _toml_key(k: str) -> str:
    bare = k.replace("-", "").replace("_", "")
    return k if bare.isascii() and bare.isalnum() else json.dumps(k)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not np.isfinite(v):
            raise OrlError(f"cannot write {v} to a world file: TOML worlds hold finite numbers")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        items = [f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items() if x is not None]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    raise OrlError(f"cannot write {v!r} to a world file")


DEFAULT_LAYOUT = data_path("worlds", "default.txt")
