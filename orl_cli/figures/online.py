"""Learning and regret curves of online experiments (``orl figures`` draws them when a store
holds online rows).

- ``<experiment>_learning.EXT``: the exact value from S of the greedy policy against the
  interaction steps (log axis), mean over runs with its 95 % confidence band (t interval of
  the mean), one line per method (its colour as in every figure), one panel per strategy, the
  optimum dashed;
- ``<experiment>_regret.EXT``: the greedy policy's value gap, sum over steps of (V* - its
  value), against steps on a linear axis (a cumulative curve on a log axis looks flat), drawn
  the same way;
- ``<experiment>_shortfall.EXT``: the acting agent's return shortfall, sum over its finished
  episodes of (V* - the return it collected), the same way;
- ``<experiment>_profile.EXT``: rliable's performance profile at the last reported step, the
  fraction of runs whose normalised value 1 - (V* - V) / |V*| exceeds tau against tau, with
  its 95 % stratified bootstrap band, one line per method, one panel per strategy (computed by
  ``report.online_aggregate.online_profile``).

With several observation dimensions the names get ``_d<dim>``; with several run ids ``main``
(or else the first) is drawn, with a note.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from orl_cli.report.ordering import order_methods

from .common import mean_band, method_colour, plt, save

CURVES = {
    "value": ("value from S of the greedy policy (exact, on the true model)", "learning"),
    "regret": ("greedy policy's value gap: sum over steps of (optimal value - value)", "regret"),
    "return_shortfall": (
        "agent's return shortfall: sum over episodes of (optimal value - return)",
        "shortfall",
    ),
}
LOG_X = {"value"}  # the cumulative curves on a linear step axis


def curve_stats(df: pd.DataFrame, column: str) -> pd.DataFrame:
    """Mean, standard error, 95 % band half-width and count over runs of ``column`` per
    (strategy, method, step)."""
    g = df.groupby(["strategy", "method", "step"])[column].agg(["mean", "std", "count"])
    g["se"] = (g["std"] / np.sqrt(g["count"])).fillna(0.0)
    g["band"] = mean_band(g["std"], g["count"])
    return g.reset_index()


def curve_figure(df: pd.DataFrame, column: str, title: str, order=None):
    """One panel per strategy, one line (mean, 95 % confidence band) per method, against
    steps."""
    log_x = column in LOG_X
    stats = curve_stats(df[df["step"] > 0] if log_x else df, column)  # log: from a checkpoint
    strategies = list(dict.fromkeys([*(order or {}).get("strategies", []), *df["strategy"]]))
    strategies = [s for s in strategies if s in set(stats["strategy"])]
    methods = [m for m in (order or {}).get("methods", []) if m in set(df["method"])]
    methods += [m for m in order_methods(df["method"].unique()) if m not in methods]
    fig, axes = plt.subplots(
        1, len(strategies), figsize=(5.2 * len(strategies), 4.2), sharey=True, squeeze=False
    )
    runs = int(df.groupby(["strategy", "method"])["run"].nunique().min())
    for ax, strategy in zip(axes[0], strategies, strict=True):
        for method in methods:
            g = stats[(stats["strategy"] == strategy) & (stats["method"] == method)]
            if g.empty or g["mean"].isna().all():
                continue
            colour = method_colour(method)
            x, m, b = g["step"].to_numpy(), g["mean"].to_numpy(), g["band"].to_numpy()
            # the model changes only at refits: a step function, as the agent saw it
            ax.plot(x, m, color=colour, label=method, linewidth=1.6, drawstyle="steps-post")
            ax.fill_between(x, m - b, m + b, color=colour, alpha=0.2, lw=0, step="post")
        if column == "value":
            opt = float(df["optimal_value"].iloc[0])
            ax.axhline(opt, color="black", linestyle="--", linewidth=1, label=f"optimal {opt:.3f}")
        if log_x:
            ax.set_xscale("log")
        ax.set_title(strategy, fontsize=10)
        ax.set_xlabel("interaction steps" + (" (log scale)" if log_x else ""))
        ax.grid(alpha=0.3, which="both")
    axes[0][0].set_ylabel(CURVES[column][0], fontsize=8)
    axes[0][-1].legend(fontsize=8, loc="best")
    fig.suptitle(f"{title}\nmean and its 95 % confidence band over {runs} runs", fontsize=10)
    fig.tight_layout()
    return fig


def _strategies(rows: list[str], order) -> list[str]:
    """The strategies of rows 'method, strategy', the spec's order first."""
    have = [r.partition(", ")[2] for r in rows]
    return [s for s in dict.fromkeys([*(order or {}).get("strategies", []), *have]) if s in have]


def profile_figure(p, order=None):
    """One panel per strategy, one step line (the profile is exact between the taus) with its
    band per method; the tables' 5 % and 1 % of the optimum marked; the legend below."""
    strategies = _strategies(p.rows, order)
    fig, axes = plt.subplots(
        1, len(strategies), figsize=(5.2 * len(strategies), 4.2), sharey=True, squeeze=False
    )
    for ax, strategy in zip(axes[0], strategies, strict=True):
        _profile_panel(ax, p, [r for r in p.rows if r.partition(", ")[2] == strategy])
        ax.set_title(strategy, fontsize=10)
    axes[0][0].set_ylabel("fraction of runs with a score above tau", fontsize=8)
    labels: dict = {}  # one entry per method over every panel
    for ax in axes[0]:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            labels.setdefault(label, handle)
    fig.legend(
        labels.values(),
        labels.keys(),
        loc="upper center",
        ncol=min(len(labels), 4),
        bbox_to_anchor=(0.5, 0.0),
        fontsize=8,
        frameon=False,
    )
    runs = min(len(x) for x in p.scores.values())
    fig.suptitle(
        f"{p.experiment}: performance profile, {p.obs_dim}-D observations (V* = {p.optimal:.3f})"
        f"\nfraction of runs above tau, its 95 % stratified bootstrap band ({p.reps} "
        f"replicates) over {runs} runs",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def _profile_panel(ax, p, rows: list[str]) -> None:
    # the first method drawn thickest: methods with the same profile (every run optimal) show
    # as nested lines instead of one hiding the other
    widths = 1.4 + 1.2 * np.arange(len(rows))[::-1]
    for row, width in zip(rows, widths, strict=True):
        method = row.partition(", ")[0]
        colour = method_colour(method)
        ax.plot(
            p.taus, p.profile[row], color=colour, label=method, lw=width, drawstyle="steps-post"
        )
        ax.fill_between(p.taus, p.low[row], p.high[row], color=colour, alpha=0.2, lw=0, step="post")
    for tau, style in ((0.95, ":"), (0.99, "--")):  # the tables' "steps to 5 % / 1 %"
        label = f"within {100 - round(100 * tau)} % of V*"
        ax.axvline(tau, color="black", linestyle=style, linewidth=0.8, label=label)
    ax.set_xlabel(f"tau: normalised value at step {p.step}, 1 - (V* - V) / |V*|", fontsize=8)
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)


def _profile(rows, exp, order, path, notes) -> list[Path]:
    """The performance profile figure of one experiment's rows of one dimension, or a note."""
    from orl_cli.report.online import online_table
    from orl_cli.report.online_aggregate import online_profile

    p = online_profile(online_table(rows, order, "paired", 0.001, bootstrap=False))
    if p is None:
        notes.append(f"{exp}: performance profile skipped (optimal value 0, or no value reported)")
        return []
    return [save(profile_figure(p, order), path)]


def online_figures(store, out: Path, fmt: str, notes: list[str]) -> list[Path]:
    """Write the learning, value-gap, shortfall and profile figures of every online
    experiment."""
    from orl_cli.store.taskfiles import ONLINE_FILES

    df = store.read(kind=ONLINE_FILES, empty_ok=True)
    if df.empty:  # an offline store: nothing of the online report is loaded (SciPy's stats)
        return []
    from orl_cli.report.online import with_shortfall

    written = []
    specs = store.manifest()["experiments"]
    for exp, d in df.groupby("experiment", sort=True):
        ids = sorted(d["run_id"].unique(), key=lambda r: (r != "main", r))
        if len(ids) > 1:
            notes.append(f"{exp}: the store holds run ids {', '.join(ids)}; plotted {ids[0]}")
        d, _ = with_shortfall(d[d["run_id"] == ids[0]])
        order = specs.get(f"{exp}/{ids[0]}", {}).get("spec", {})
        dims = sorted(d["obs_dim"].unique())
        for dim in dims:
            rows = d[d["obs_dim"] == dim]
            stem = exp if len(dims) == 1 else f"{exp}_d{dim}"
            for column, (_, name) in CURVES.items():
                title = f"{exp}: {name} curves, {dim}-D observations"
                fig = curve_figure(rows, column, title, order)
                written.append(save(fig, out / f"{stem}_{name}.{fmt}"))
            written += _profile(rows, exp, order, out / f"{stem}_profile.{fmt}", notes)
    return written


__all__ = ["curve_figure", "curve_stats", "online_figures", "profile_figure"]
