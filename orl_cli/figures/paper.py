"""The paper's figures with matplotlib (Agg backend, no display needed).

- Figure 1 (``fig1_world``): the grid world, cells coloured by type, S and G marked.
- Figure 2 (``fig2_observations``): a seeded draw of the 2-D observations, by class.
- Figure 3(a) (``fig3a_comp_reg``): KL of Comp(2) against the gating regularisation ``reg``
  (log axis), mean ± std over runs per N, from the ``fig3a`` experiment of a result store.
- Figure 3(b) (``fig3b_sim_sigma``): KL of Sim against the kernel width sigma, from ``fig3b``.

Figures 1-2 need no store; 3(a)/3(b) are skipped with a note when the store lacks their
experiment. Files are written atomically (temporary file, then ``os.replace``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

from .common import FIG_FORMATS, N_COLOURS, mean_band, method_colour, save
from .world import observations_figure, world_figure

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from orl_cli.errors import OrlError  # noqa: E402

NAMES = {
    "fig1": "fig1_world",
    "fig2": "fig2_observations",
    "fig3a": "fig3a_comp_reg",
    "fig3b": "fig3b_sim_sigma",
}


@dataclass
class FiguresReport:
    written: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _param(row_params, method: str, key: str) -> float | None:
    try:
        v = json.loads(row_params if isinstance(row_params, str) else "{}").get(key)
    except (json.JSONDecodeError, AttributeError, TypeError):
        v = None
    if isinstance(v, int | float) and not isinstance(v, bool):
        return float(v)
    from orl_cli.estimators import parse_method

    try:  # fall back on the method's label (e.g. 'Comp(2)' has reg = 1e-3)
        return float(parse_method(method).params[key])
    except (OrlError, KeyError, TypeError, ValueError):
        return None


def curve_data(df: pd.DataFrame, key: str) -> pd.DataFrame:
    """Mean, std and count of kl per (n, parameter) for the rows of one experiment."""
    d = df[df["kl"].notna()].copy()
    d["x"] = [_param(p, m, key) for p, m in zip(d["params"], d["method"], strict=True)]
    d = d[d["x"].notna()]
    g = d.groupby(["n", "x"])["kl"].agg(["mean", "std", "count"]).reset_index()
    return g.sort_values(["n", "x"], kind="stable").reset_index(drop=True)


def sweep_figure(
    df: pd.DataFrame,
    key: str,
    *,
    log_x: bool,
    title: str,
    xlabel: str,
    mark: tuple[float, str] | None = None,
):
    """KL (mean ± std band over runs) against a hyper-parameter, one line per N."""
    data = curve_data(df, key)
    if data.empty:
        raise OrlError(f"no rows with a '{key}' parameter and a KL value")
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    runs = []
    for i, (n, g) in enumerate(data.groupby("n", sort=True)):
        colour = N_COLOURS[i % len(N_COLOURS)]
        x, m = g["x"].to_numpy(), g["mean"].to_numpy()
        s = np.nan_to_num(g["std"].to_numpy())
        ax.plot(x, m, marker="o", color=colour, label=f"N = {n} transitions (mean)")
        ax.fill_between(
            x,
            m - s,
            m + s,
            color=colour,
            alpha=0.2,
            linewidth=0,
            label=f"N = {n}: ± 1 std over runs",
        )
        runs.append(int(g["count"].min()))
    if mark:
        ax.axvline(mark[0], color="grey", linestyle=":", linewidth=1)
        ax.annotate(
            mark[1],
            (mark[0], 1),
            xycoords=("data", "axes fraction"),
            xytext=(3, -12),
            textcoords="offset points",
            fontsize=8,
            color="dimgrey",
        )
    if log_x:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("mean KL(true || estimated) per state-action pair")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    r = min(runs)
    dims = "/".join(str(int(d)) for d in sorted(df["obs_dim"].unique())) if "obs_dim" in df else "?"
    ax.set_title(
        f"{title}\n{dims}-D observations, mean ± std over {r} run{'s' if r != 1 else ''}",
        fontsize=10,
    )
    return fig


CALIBRATION = "calibrate-obs-std"
CALIBRATED_METHODS = ("Comp(2)", "Comp(CV)", "Sim(fixed)", "Sim(CV)")


def _calibration_rows(store_df: pd.DataFrame | None) -> pd.DataFrame | None:
    """The calibrate-obs experiments' KL rows with their std, or None without them."""
    if store_df is None or "experiment" not in store_df:
        return None
    exp = store_df["experiment"].astype(str)
    rows = store_df[exp.str.startswith(CALIBRATION) & store_df["kl"].notna()].copy()
    if rows.empty:
        return None
    rows["std"] = rows["experiment"].astype(str).str[len(CALIBRATION) :].astype(float)
    return rows


def calibration_figure(rows: pd.DataFrame):
    """KL of Comp(2), Comp(CV), Sim(fixed) and Sim(CV) against the observation std, one
    panel per N (mean over runs, its 95 % confidence band), the paper's Table 1 value as a
    dotted line; each method in its colour of every figure."""
    from orl_cli.report.published import load_published

    pub = load_published()
    pub = pub[pub["table"] == 1].set_index(["method", "N"])["mean"]
    ns = sorted(int(n) for n in rows["n"].unique())
    fig, axes = plt.subplots(1, len(ns), figsize=(5.2 * len(ns), 4.2), squeeze=False)
    for ax, n in zip(axes[0], ns, strict=True):
        g = rows[rows["n"] == n]
        for m in CALIBRATED_METHODS:
            d = g[g["method"] == m].groupby("std")["kl"].agg(["mean", "std", "count"])
            if d.empty:
                continue
            colour = method_colour(m)
            x, mean = d.index.to_numpy(), d["mean"].to_numpy()
            band = mean_band(d["std"], d["count"])
            ax.plot(x, mean, marker="o", color=colour, label=m)
            ax.fill_between(x, mean - band, mean + band, color=colour, alpha=0.12, linewidth=0)
            if (m, n) in pub.index:
                ax.axhline(pub[(m, n)], color=colour, linestyle=":", linewidth=1)
        ax.set_title(f"N = {n} (dotted: the paper's Table 1)", fontsize=10)
        ax.set_xlabel("std of the observation classes (means (1, 1) and (4, 4))")
        ax.set_ylabel("mean KL(true || estimated)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    r = int(rows.groupby(["experiment", "n", "method"])["run"].nunique().min())
    fig.suptitle(
        f"Calibration of the observation noise, mean and its 95 % band over {r} runs", fontsize=11
    )
    fig.tight_layout()
    return fig


def _experiment_rows(store_df: pd.DataFrame | None, name: str, notes: list[str]):
    if store_df is None or store_df.empty:
        return None
    d = store_df[store_df["experiment"] == name]
    if d.empty:
        return None
    ids = sorted(d["run_id"].unique(), key=lambda r: (r != "main", r))
    if len(ids) > 1:
        notes.append(f"{name}: the store holds run ids {', '.join(ids)}; plotted {ids[0]}")
    d = d[d["run_id"] == ids[0]]
    dims = sorted(d["obs_dim"].unique())
    if len(dims) > 1:
        notes.append(f"{name}: plotted obs_dim {dims[0]} of {', '.join(map(str, dims))}")
        d = d[d["obs_dim"] == dims[0]]
    return d


def make_figures(
    store_dir: str | Path | None,
    out_dir: str | Path,
    fmt: str = "png",
    seed: int = 0,
    world=None,
) -> FiguresReport:
    """Write figures 1, 2, 3(a), 3(b) into ``out_dir``; 3(a)/3(b) need a store with them."""
    if fmt not in FIG_FORMATS:
        raise OrlError(f"unknown figure format {fmt!r}: use one of {', '.join(FIG_FORMATS)}")
    store_df = None
    if store_dir is not None:
        from orl_cli.store.results import ResultStore

        root = Path(store_dir)
        if not root.is_dir():
            raise OrlError(f"results directory {root} not found: run 'orl run' first")
        try:
            store_df = ResultStore(root).read()
        except OrlError as exc:
            if "holds no results" not in str(exc):
                raise
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OrlError(f"cannot create {out}: {exc.strerror}") from None
    if world is None:
        from orl_cli.world.files import load_world

        world = load_world()
    rep = FiguresReport()
    if store_dir is None or _paper_world_in(store_dir, world):
        rep.written.append(save(world_figure(world), out / f"{NAMES['fig1']}.{fmt}"))
        fig2 = observations_figure(world, seed)
        rep.written.append(save(fig2, out / f"{NAMES['fig2']}.{fmt}"))
    else:
        rep.notes.append(
            "Figures 1-2 (the paper's world) skipped: no experiment of the store uses it; "
            "each experiment's own world is drawn as <experiment>_world"
        )
    plans = (
        (
            "fig3a",
            "reg",
            True,
            "Figure 3(a): Comp(2) KL against the gating regularisation",
            "reg: L2 penalty of the logistic-regression gating (log scale)",
            (1e-3, "reg = 0.001 (Comp(2))"),
        ),
        (
            "fig3b",
            "sigma",
            False,
            "Figure 3(b): Sim KL against the Gaussian kernel width",
            "sigma: width of the Gaussian similarity kernel",
            (2.5, "sigma = 2.5 (Sim(fixed))"),
        ),
    )
    cal = _calibration_rows(store_df)
    if cal is not None:
        path = out / f"calibration_obs_std.{fmt}"
        rep.written.append(save(calibration_figure(cal), path))
    for name, key, log_x, title, xlabel, mark in plans:
        rows = _experiment_rows(store_df, name, rep.notes)
        if rows is None:
            rep.notes.append(
                f"{NAMES[name]} skipped: the store has no '{name}' results "
                f"(run 'orl run {name} --results DIR')"
            )
            continue
        fig = sweep_figure(rows, key, log_x=log_x, title=title, xlabel=xlabel, mark=mark)
        rep.written.append(save(fig, out / f"{NAMES[name]}.{fmt}"))
    if store_dir is not None:  # learning and regret curves of online experiments
        from orl_cli.store.results import ResultStore

        from .online import online_figures
        from .store import store_figures

        store = ResultStore(store_dir)
        rep.written += store_figures(store, out, fmt, rep.notes, world, df=store_df)
        rep.written += online_figures(store, out, fmt, rep.notes)
    return rep


def _paper_world_in(store_dir, world) -> bool:
    """Whether an experiment of the store, offline or online, uses ``world`` (or it has none)."""
    from orl_cli.store.results import ResultStore

    from .store import world_keys_of

    entries = ResultStore(store_dir).manifest().get("experiments", {}).values()
    specs = [s for s in map(world_keys_of, entries) if s is not None]
    if not specs:  # an empty store: the paper's figures, as always
        return True
    for spec in specs:
        try:
            if spec.world().fingerprint == world.fingerprint:
                return True
        except (OrlError, TypeError, ValueError, AttributeError):  # a hand-edited spec
            continue
    return False


__all__ = [
    "FiguresReport",
    "curve_data",
    "make_figures",
    "observations_figure",
    "sweep_figure",
    "world_figure",
]
