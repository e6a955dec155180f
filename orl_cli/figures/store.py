"""Figures for any result store: each experiment's own world and observations, and its KL and
value against N (mean with a ± std band, one line per method).

The paper's Figures 1-3 (``paper.py``) show the paper's world; an experiment on another world
(a terrain world, a random layout, a user's dataset) gets ``<experiment>_world`` and
``<experiment>_observations`` drawn from its own spec, as stored in the store's manifest.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pandas as pd

from orl_cli.errors import OrlError

MAX_LINES = 10  # more methods than this make an unreadable figure
SWEEPS = ("fig3a", "fig3b")  # drawn against their parameter by figures.sweep_figure
LABELS = {"kl": "mean KL(true || estimated)", "value": "value from S of the planned policy"}


def spec_of(entry: dict):
    """The offline Spec of a manifest entry, or None (online, or a spec this orl cannot read)."""
    from orl_cli.experiments.offline import Spec

    d = entry.get("spec") if isinstance(entry, dict) else None
    if not isinstance(d, dict) or d.get("kind", "offline") != "offline":
        return None
    names = {f.name for f in dataclasses.fields(Spec)}
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in names}
    try:  # a hand-edited manifest may hold anything: such a spec is no spec
        if isinstance(d.get("obs_means"), list):
            kwargs["obs_means"] = tuple(tuple(m) for m in d["obs_means"])
        return Spec(**kwargs)
    except (TypeError, ValueError):
        return None


def world_keys_of(entry: dict):
    """The world keys (``WorldKeys``) of a manifest entry of either kind, or None."""
    from orl_cli.experiments.keys import WorldKeys

    d = entry.get("spec") if isinstance(entry, dict) else None
    if not isinstance(d, dict):
        return None
    names = {f.name for f in dataclasses.fields(WorldKeys)}
    kwargs = {k: v for k, v in d.items() if k in names}
    try:
        if isinstance(d.get("obs_means"), list):
            kwargs["obs_means"] = tuple(tuple(m) for m in d["obs_means"])
        return WorldKeys(**kwargs)
    except (TypeError, ValueError):
        return None


def versus_n_figure(rows: pd.DataFrame, metric: str, title: str):
    """One line per method of ``metric`` against N, the mean over runs with its 95 %
    confidence band (seven methods overlap: a ± std band would hide which differ)."""
    import matplotlib.pyplot as plt

    from orl_cli.report.ordering import order_methods

    from .common import mean_band, method_colour

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    methods = order_methods(rows["method"].unique())
    for m in methods:
        g = rows[rows["method"] == m].groupby("n")[metric].agg(["mean", "std", "count"])
        x, mean = g.index.to_numpy(), g["mean"].to_numpy()
        band = mean_band(g["std"], g["count"])
        line = ax.plot(x, mean, marker="o", color=method_colour(m), label=m)[0]
        ax.fill_between(x, mean - band, mean + band, color=line.get_color(), alpha=0.15, lw=0)
    if metric == "value" and rows["optimal_value"].notna().any():
        ax.axhline(rows["optimal_value"].mean(), color="black", linestyle=":", label="optimal")
    if metric == "kl":  # Single task sits far above the shared estimates
        ax.set_yscale("log")
    ax.set_xlabel("N (transitions)")
    ax.set_ylabel(LABELS[metric] + (" (log scale)" if metric == "kl" else ""))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    runs = int(rows.groupby(["n", "method"])["run"].nunique().min())
    runs_text = f"{runs} run{'s' if runs != 1 else ''}"
    ax.set_title(f"{title}\nmean and its 95 % confidence band over {runs_text}", fontsize=10)
    return fig


def store_figures(
    store, out: Path, fmt: str, notes: list[str], paper_world, df: pd.DataFrame | None = None
) -> list[Path]:
    """Per experiment of ``store``: its world and observations where its world is not the
    paper's, and KL / value against N; what is skipped is said in ``notes``. ``df``: the
    store's rows, if the caller has read them already."""
    from .common import save

    if df is None:
        try:
            df = store.read()
        except OrlError:
            return []
    written = []
    for key, entry in sorted(store.manifest().get("experiments", {}).items()):
        spec = spec_of(entry)
        exp = key.split("/")[0]
        if spec is None:
            continue
        rows = df[df["experiment"].astype(str) == exp]
        if "run_id" in rows:
            rows = rows[rows["run_id"].astype(str) == key.split("/")[-1]]
        written += _world_figures(spec, exp, out, fmt, notes, paper_world)
        if rows.empty:
            continue
        if exp in SWEEPS:  # Figures 3(a) and 3(b) draw them against their parameter
            continue
        if rows["method"].nunique() > MAX_LINES:
            notes.append(f"{exp}: KL/value against N skipped ({rows['method'].nunique()} methods)")
            continue
        if rows["n"].nunique() < 2:
            notes.append(f"{exp}: KL/value against N skipped (one N only)")
            continue
        for metric in ("kl", "value"):
            if metric not in rows or rows[metric].isna().all():
                continue
            for dim, g in rows[rows[metric].notna()].groupby("obs_dim"):
                title = f"{exp}: {metric.upper() if metric == 'kl' else 'value'}, {dim}-D"
                if metric == "value" and getattr(spec, "ties", "first") != "first":
                    title += f", ties: {spec.ties}"
                fig = versus_n_figure(g, metric, title)
                written.append(save(fig, out / f"{exp}_d{dim}_{metric}_vs_n.{fmt}"))
    return written


def _world_figures(spec, exp, out, fmt, notes, paper_world) -> list[Path]:
    from orl_cli.world.worlds import World

    from .common import save
    from .world import observations_figure, world_figure

    try:
        world = spec.world()
        classes = spec.classes
    except OrlError as exc:
        notes.append(f"{exp}: its world and observations skipped ({exc})")
        return []
    except (TypeError, ValueError, AttributeError):  # a value of a type orl never writes
        notes.append(
            f"{exp}: its world and observations skipped (its spec in the manifest holds a "
            "value of the wrong type: edited by hand?)"
        )
        return []
    if not isinstance(world, World):  # Taxi, a CSV log: states without cells to draw
        notes.append(f"{exp}: its world and observations skipped (a tabular MDP, no grid)")
        return []
    same = world.fingerprint == paper_world.fingerprint and classes is None
    if same:
        return []  # the paper's Figures 1-2 show it
    written = [save(world_figure(world), out / f"{exp}_world.{fmt}")]
    if spec.dataset:
        notes.append(f"{exp}: observations figure skipped (a user's dataset)")
        return written
    fig = observations_figure(world, 0, classes=classes)
    written.append(save(fig, out / f"{exp}_observations.{fmt}"))
    return written
