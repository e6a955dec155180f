"""Loading spec files: one TOML preamble, then the offline or the online spec (its ``kind``), or
one spec per value of its ``vary`` key."""

from __future__ import annotations

from pathlib import Path

from orl_cli.errors import OrlError

from .keys import number_key, read_toml
from .offline import Spec, build_spec

VARY_KEYS = {"obs_std": "std", "fail_slippery": "fs", "fail_normal": "fn", "gamma": "gamma"}


def load_specs(spec: str | Path) -> list[Spec]:
    """The specs of a file: one, or one per value of its ``vary`` key (e.g. ``vary =
    {obs_std = [0.5, 1.0]}`` gives experiments NAME-std0.5 and NAME-std1, each with that value)."""
    path, raw = read_toml(spec)
    kind = raw.pop("kind", "offline")
    if kind == "online":  # an agent learning online (``online.py``, imported for it alone:
        from .online import load_online_spec  # its agents load scipy.sparse, ~0.25 s)

        return [load_online_spec(path, raw)]
    if kind != "offline":
        raise OrlError(f"{path}: 'kind' must be offline (the default) or online, not {kind!r}")
    if "vary" not in raw:
        return [build_spec(raw, path)]
    vary = raw.pop("vary")
    if not isinstance(vary, dict) or len(vary) != 1 or next(iter(vary)) not in VARY_KEYS:
        raise OrlError(
            f"{path}: 'vary' must be one of {', '.join(VARY_KEYS)} with a list of values"
        )
    ((key, values),) = vary.items()
    if key in raw:
        raise OrlError(f"{path}: {key!r} is both set and varied: drop one")
    if not isinstance(values, list) or not values:
        raise OrlError(f"{path}: 'vary.{key}' must be a non-empty list of distinct numbers")
    seen: dict[str, object] = {}
    for v in values:  # all checked before any spec is built (and any store written)
        number_key(v, f"vary.{key}", path)
        shown = f"{float(v):g}"  # what names the variant: equal names would share a store
        if shown in seen:
            same = (
                "are the same number"
                if float(v) == float(seen[shown])
                else (f"both name the variant {key}={shown}")
            )
            raise OrlError(
                f"{path}: 'vary.{key}' values {seen[shown]!r} and {v!r} {same}: give numbers "
                "that differ in their first 6 significant digits"
            )
        seen[shown] = v
    specs = []
    for shown, v in seen.items():
        name = f"{raw.get('name', '')}-{VARY_KEYS[key]}{shown}"
        specs.append(build_spec({**raw, key: v, "name": name, "variant": f"{key}={shown}"}, path))
    return specs


def load_spec(spec: str | Path) -> Spec:
    """Read and validate a spec; every problem is a one-line OrlError naming file and key."""
    specs = load_specs(spec)
    if len(specs) > 1:
        raise OrlError(f"{specs[0].source}: a spec with variants: use load_specs")
    return specs[0]
