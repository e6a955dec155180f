"""``orl data``, ``fit``, ``eval``, ``plan``, ``export`` and ``compare``: one dataset and its
models (registered on ``app.app``)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer
from rich.text import Text

from orl_cli.errors import OrlError
from orl_cli.labels import VALID_FORMS, params_text
from orl_cli.utils.atomic import check_writable
from orl_cli.utils.caught import recorded_warnings
from orl_cli.utils.limits import check_seed

from .app import (
    FAIL_N_HELP,
    FAIL_S_HELP,
    GAMMA_HELP,
    TRUTH_HELP,
    WORLD_HELP,
    app,
    err,
    out,
    progress_bar,
    rewards_option,
    rewards_text,
    user_errors,
    warn,
    world_from_options,
)
from .io import busy, json_text, path_option
from .ties import rule_info, rule_suffix, tie_rule, tie_seed_option, ties_option
from .world import gym_kwargs

# the options several commands share (Typer reads them as metadata: one object serves all)
DATASET_DIR = typer.Argument(..., help="Dataset directory (from 'orl data').", metavar="DIR")
GYM_PROGRESS_N = 200_000  # --from-gym collections from this size on show a progress bar
PLANNED_MODEL = typer.Option("true", help="'true' (the truth) or a model file from 'orl fit'.")


def _classes(obs_means: str | None, obs_std: float | None):
    """The Gaussian observation classes the options ask for, or None for the default."""
    if obs_means is None and obs_std is None:
        return None
    from orl_cli.world.observations import GaussianClasses, parse_means

    default = GaussianClasses()
    means = parse_means(obs_means) if obs_means is not None else default.means
    return GaussianClasses(means, default.std if obs_std is None else obs_std)


@app.command("data")
@user_errors
def data(
    out_dir: Path = typer.Option(..., "--out", help="Directory to write the dataset into."),
    layout: Path | None = typer.Option(None, "--world", "--layout", help=WORLD_HELP),
    random_size: int | None = typer.Option(None, help="Use a seeded random KxK layout."),
    layout_seed: int = typer.Option(0, help="Seed of the random layout."),
    obs_dim: int = typer.Option(2, help="Observation dimension (2 or 10 in the paper)."),
    obs_kind: str = typer.Option("gaussian", help="gaussian or discrete observations."),
    n: int = typer.Option(200, "-n", "--n", help="Number of transitions."),
    seed: int = typer.Option(0, help="Seed of observations and transitions."),
    gamma: float | None = typer.Option(None, help=GAMMA_HELP),
    fail_slippery: float | None = typer.Option(None, help=FAIL_S_HELP),
    fail_normal: float | None = typer.Option(None, help=FAIL_N_HELP),
    obs_std: float | None = typer.Option(
        None,
        help="Std of the Gaussian observation classes (paper's world; default 0.75, fitted on"
        " held-out seeds: docs/paper.md).",
    ),
    obs_means: str | None = typer.Option(
        None, help="Means of the normal and slippery classes, e.g. 1,1:4,4 (the default)."
    ),
    from_gym: str | None = typer.Option(
        None, "--from-gym", help="Collect from this Gymnasium environment instead (see orl gym)."
    ),
    map_name: str | None = typer.Option(None, help="--from-gym FrozenLake: its map (4x4, 8x8)."),
    slippery: bool | None = typer.Option(
        None, "--slippery/--no-slippery", help="--from-gym: the environment's is_slippery."
    ),
    collect: str = typer.Option(
        "uniform", help="Collection policy: uniform (the paper's), random-walk or epsilon-greedy."
    ),
    epsilon: float = typer.Option(
        0.1, help="epsilon-greedy: probability of a random action instead of the optimal one."
    ),
    regions: str | None = typer.Option(
        None, help="Regions: state (default), pair, block:K, ,none:F (e.g. block:3,none:0.2)."
    ),
    from_csv: Path | None = typer.Option(
        None, "--from-csv", help="Take the transitions of a CSV log instead (any discrete MDP)."
    ),
    csv_truth: Path | None = typer.Option(
        None, "--truth", help="--from-csv: the true model, CSV (state, action, next_state, prob)."
    ),
    csv_observations: Path | None = typer.Option(
        None, "--observations", help="--from-csv: features per state, CSV (state, f0, f1, ...)."
    ),
    start: str | None = typer.Option(None, help="--from-csv: the start state's id."),
    from_minari: str | None = typer.Option(
        None, "--from-minari", help="Take the episodes of a local Minari dataset (id or directory)."
    ),
    actions: str = typer.Option(
        "gym", help="--from-minari: the action ids' order, gym (Minari's own) or orl."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
):
    """Sample N transitions with observations: uniformly over learnable state-action pairs
    (the paper's), or in episodes from S (--collect random-walk or epsilon-greedy).

    Writes DIR/world.json, transitions.parquet, observations.parquet, regions.parquet
    (schemas in docs/formats.md). With --from-gym the transitions and their rewards come from
    the Gymnasium environment itself, put in each drawn pair's state. --regions groups the
    pairs into observed regions other than one per state (paper section 3.2). With --from-csv
    the MDP (states, actions, outcome classes) comes from a CSV log and its --truth; with
    --from-minari from a Minari dataset's episodes, its environment's P the truth.

    \b
    Example: orl data --out runs/d1 --obs-dim 2 -n 200 --seed 1 --collect random-walk
    """
    from orl_cli.datasets.collect import collector
    from orl_cli.datasets.dataset import sample_dataset, save_dataset
    from orl_cli.world.regions import RegionLayout

    grouping = RegionLayout.parse(regions) if regions is not None else None
    if n < 0:
        raise OrlError(f"-n {n}: the number of transitions must be non-negative")
    gather = collector(collect, epsilon)
    check_seed(seed, "--seed")
    sources = [
        f
        for f, v in (
            ("--from-csv", from_csv),
            ("--from-gym", from_gym),
            ("--from-minari", from_minari),
        )
        if v is not None
    ]
    if len(sources) > 1:
        raise OrlError(f"{' and '.join(sources)}: give one source of data")
    own_world = (
        ("--world", layout),
        ("--random-size", random_size),
        ("--fail-slippery", fail_slippery),
        ("--fail-normal", fail_normal),
        ("--obs-std", obs_std),
        ("--obs-means", obs_means),
    )
    if from_minari is not None:
        collected = (("--collect", None if collect == "uniform" else collect),)
        _refuse_unused("--from-minari", own_world + collected)
        from orl_cli.gym.minari_source import minari_dataset

        g = 0.99 if gamma is None else gamma
        ds = minari_dataset(from_minari, obs_dim, obs_kind, seed, g, grouping, actions)
    elif from_csv is not None:
        from orl_cli.datasets.csvsource import csv_dataset

        g = 0.99 if gamma is None else gamma
        ds = csv_dataset(from_csv, csv_truth, csv_observations, gamma=g, start=start)
    elif csv_truth is not None or csv_observations is not None or start is not None:
        raise OrlError("--truth, --observations and --start go with --from-csv")
    elif from_gym is not None:
        _refuse_unused("--from-gym", own_world)
        from orl_cli.gym.importer import gym_dataset

        kwargs = gym_kwargs(map_name, slippery)
        g = 0.99 if gamma is None else gamma
        # a bar only for a long collection (a Gymnasium step is Python: 10^7 take minutes),
        # shown from its first report on: the checks before the collection print alone
        progress, bar = progress_bar(as_json or n < GYM_PROGRESS_N, from_gym, "", total=n)
        shown = []

        def report(done: int) -> None:
            if not shown:
                shown.append(progress.start())
            progress.update(bar, completed=done)

        try:
            ds = gym_dataset(
                from_gym,
                n,
                seed,
                obs_dim,
                obs_kind,
                g,
                grouping,
                collect,
                epsilon,
                report,
                **kwargs,
            )
        finally:
            if shown:
                progress.stop()
    else:
        if map_name is not None or slippery is not None:
            raise OrlError("--map-name and --slippery go with --from-gym")
        w = world_from_options(layout, random_size, layout_seed, gamma, fail_slippery, fail_normal)
        classes = _classes(obs_means, obs_std)
        ds = sample_dataset(
            w,
            n,
            seed,
            obs_dim=obs_dim,
            obs_kind=obs_kind,
            regions=grouping,
            classes=classes,
            transitions=gather,
        )
    save_dataset(ds, out_dir)
    how = "" if collect == "uniform" else f" by {collect}"
    free = int((ds.regions.region < 0).sum())
    if as_json:
        info = {
            "out": str(out_dir),
            "n": ds.n,
            "regions": len(ds.observations),
            "pairs_in_no_region": free,
            "obs_dim": int(ds.observations.shape[1]),
            "obs_kind": obs_kind,
            "collect": collect,
            "rewards": ds.rewards is not None,
            "world": ds.world.name,
            "world_fingerprint": ds.world.fingerprint,
        }
        print(json_text(info))
        return
    err.print(
        f"wrote {ds.n} transitions{how}, {len(ds.observations)} regions "
        f"({ds.observations.shape[1]}-D {'from the CSV' if from_csv else obs_kind})"
        f"{f', {free} pairs in no region' if free else ''} to {out_dir}"
    )


def _refuse_unused(source: str, given) -> None:
    """One line for options that a source of its own world and dynamics would ignore."""
    unused = [flag for flag, value in given if value is not None]
    if unused:
        raise OrlError(
            f"{' and '.join(unused)}: {source} brings its own world, dynamics and data "
            f"(orl's layouts take these options): leave them out with {source}"
        )


@app.command("fit")
@user_errors
def fit(
    directory: Path = DATASET_DIR,
    methods: list[str] = typer.Option(
        ["Comp(CV)"], "--method", "-m", metavar="METHOD", help=f"Method: {VALID_FORMS}."
    ),
    seed: int = typer.Option(0, help="Seed of EM restarts and CV folds."),
    out_file: Path = typer.Option(..., "--out", help="Model file to write (Parquet)."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary."),
):
    """Estimate the transition model of every learnable pair and write it as Parquet.

    Rows (state, action, next_state, prob) sum to 1 per pair; the method, its chosen
    parameters and the orl version are kept in the file's metadata.

    \b
    Example: orl fit runs/d1 --method "Comp(CV)" --seed 0 --out runs/d1/comp_cv.parquet
    """

    from orl_cli.datasets.dataset import load_dataset
    from orl_cli.datasets.modelfile import write_model
    from orl_cli.estimators import fit_dataset, fit_summary, parse_method

    check_seed(seed, "--seed")
    if len(methods) > 1:
        raise OrlError(
            "orl fit fits one method (-m given more than once): use 'orl compare DIR -m A -m B' "
            "to fit several on one dataset"
        )
    m = parse_method(methods[0])
    ds = load_dataset(directory)
    check_writable(out_file, "model file")  # before the fit
    t0 = time.perf_counter()
    with recorded_warnings() as caught, busy(err, ds.world, f"fitting {m.label}"):
        probs, est = fit_dataset(ds, m, seed=seed)
    seconds = time.perf_counter() - t0
    params = est.chosen_params()
    write_model(out_file, ds.world, probs, m.label, params)
    for w in caught:
        warn(w.message)
    info = {"method": m.label, "params": params, **fit_summary(est)}
    info.update({"n": ds.n, "fit_seconds": seconds, "out": str(out_file)})
    if as_json:
        print(json_text(info))
        return
    out.print(fit_line(info), highlight=False, soft_wrap=True)


def _dataset_and_model(directory: Path, model: str, truth: str | None, rewards: str):
    """What eval, plan and export take: the dataset, the probabilities of ``--model`` (``true``:
    the truth), the truth (None: unknown), the rewards to plan with (None: the world's;
    ``rewards``: 'world' or 'data') and where the model and the truth come from."""
    from orl_cli.datasets.dataset import load_dataset
    from orl_cli.datasets.modelfile import read_model
    from orl_cli.datasets.truth import check_support, resolve_truth
    from orl_cli.planning.rewards import check_rewards, rewards_for

    check_rewards(rewards)
    ds = load_dataset(directory)
    p_true, where = resolve_truth(directory, ds.world, truth)
    check_support(ds, p_true, f"the truth ({where})")
    origin: dict = {"model": model, "truth": where}
    if model == "true":
        if p_true is None:
            raise OrlError("--model true needs a truth: leave out --truth none")
        probs = p_true
    else:
        probs, meta = read_model(path_option(model, "--model"), ds.world)
        origin.update({k: meta[k] for k in ("method", "params") if k in meta})
    return ds, probs, p_true, rewards_for(ds, rewards), origin


@app.command("eval")
@user_errors
def evaluate(
    directory: Path = DATASET_DIR,
    model: str = typer.Option("true", help="'true' or a model file from 'orl fit'."),
    truth: str | None = typer.Option(None, help=TRUTH_HELP),
    planner: str = typer.Option("policy-iteration", help="policy-iteration or value-iteration."),
    seed: int = typer.Option(0, help="Seed of the CV folds (when there is no truth)."),
    rewards: str = rewards_option(),
    ties: str = ties_option(),
    tie_seed: int | None = tie_seed_option(),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
):
    """KL of a model to the true one, and the value of the policy planned on it.

    The policy is planned on the model and evaluated exactly on the truth from S (--json also
    lists it: learnable state id -> action name). With --truth none (no true model known) it
    reports what can be known instead: the policy's value under the model itself, and the
    held-out log-likelihood of the model's method by 5-fold CV on the dataset.

    \b
    Example: orl eval runs/d1 --model runs/d1/comp_cv.parquet --truth none --json
    """
    from orl_cli.experiments.compare import cv_loglik
    from orl_cli.planning.metrics import evaluate_model, model_value
    from orl_cli.planning.policy import plan_policy
    from orl_cli.planning.solve import PLANNERS

    if planner not in PLANNERS:
        raise OrlError(f"unknown planner {planner!r}: use one of {', '.join(PLANNERS)}")
    check_seed(seed, "--seed")
    rule = tie_rule(ties, tie_seed)
    ds, probs, p_true, planned_rewards, info = _dataset_and_model(directory, model, truth, rewards)
    info["rewards"] = rewards_text(planned_rewards)
    info.update(rule_info(*rule))
    with busy(err, ds.world, "planning on the model and on the truth"):
        if p_true is not None:
            info.update(evaluate_model(ds.world, probs, planner, p_true, planned_rewards, *rule))
        info["model_value"] = model_value(ds.world, probs, planner, planned_rewards, *rule)
    if p_true is None and "method" in info:
        info["cv_loglik"] = cv_loglik(ds, info["method"], seed)
    if as_json:
        policy = plan_policy(ds.world, probs, planner, planned_rewards, None, *rule)
        info["policy"] = policy.action_names()
        print(json_text(info))
        return
    if p_true is None:
        cv = f", CV log-likelihood {info['cv_loglik']:.4f}" if "cv_loglik" in info else ""
        out.print(
            f"model {model}: no true model known (KL and true value undefined); value under "
            f"the model {info['model_value']:.4f}{cv}",
            highlight=False,
        )
        return
    out.print(
        f"model {model}: KL {info['kl']:.4f}, value {info['value']:.4f} "
        f"(optimal {info['optimal_value']:.4f}){rule_suffix(*rule)}",
        highlight=False,
        soft_wrap=True,
    )


@app.command("plan")
@user_errors
def plan_cmd(
    directory: Path = DATASET_DIR,
    model: str = PLANNED_MODEL,
    out_file: Path = typer.Option(..., "--out", help="Policy file to write (Parquet)."),
    png: Path | None = typer.Option(
        None,
        "--png",
        help="Also draw the policy (.png or .pdf): arrows over its value under the model and "
        "its true value, the terrains marked.",
    ),
    truth: str | None = typer.Option(None, help=TRUTH_HELP),
    planner: str = typer.Option("policy-iteration", help="policy-iteration or value-iteration."),
    rewards: str = rewards_option(),
    ties: str = ties_option(),
    tie_seed: int | None = tie_seed_option(),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary."),
):
    """Plan the greedy policy on a model and write it: one row (state, action, value) per
    learnable state, value being the policy's exact value under that model.

    Rewards are the world's, or with --rewards data estimated from the dataset's reward column.
    The summary also gives the policy's value from S on the truth, where one is known.

    \b
    Example: orl plan runs/d1 --model true --out runs/d1/policy.parquet --png runs/d1/policy.png
    """
    from orl_cli.figures.policy import check_drawable, check_figure_path, draw_policy
    from orl_cli.planning.policy import plan_policy, policy_value_on, write_policy

    if png is not None:
        check_figure_path(png)  # before any work
    check_writable(out_file, "policy file")
    rule = tie_rule(ties, tie_seed)
    ds, probs, p_true, planned_rewards, origin = _dataset_and_model(
        directory, model, truth, rewards
    )
    if png is not None:
        check_drawable(ds.world)  # before planning
    origin["rewards"] = rewards_text(planned_rewards)
    policy = plan_policy(ds.world, probs, planner, planned_rewards, origin, *rule)
    write_policy(out_file, ds.world, policy)
    if png is not None:
        label = origin.get("method", "the true model" if model == "true" else model)
        draw_policy(png, ds.world, policy, f"greedy policy planned on {label}", p_true)
    true_value = None if p_true is None else policy_value_on(ds.world, p_true, policy)
    info = {
        **policy.meta,
        "model_value": policy.start_value,
        "value": true_value,
        "out": str(out_file),
        "png": None if png is None else str(png),
    }
    if as_json:
        print(json_text(info))
        return
    drawn = f" and {png}" if png is not None else ""
    known = "no true model known" if p_true is None else f"{true_value:.4f} on the truth"
    out.print(
        f"policy planned on model {model}{rule_suffix(*rule)}: value from S "
        f"{policy.start_value:.4f} under the model, {known} -> {out_file}{drawn}",
        highlight=False,
        soft_wrap=True,
    )


@app.command("export")
@user_errors
def export_cmd(
    directory: Path = DATASET_DIR,
    model: str = PLANNED_MODEL,
    to: str = typer.Option(..., "--to", help="quantecon, mdptoolbox or npz."),
    out_file: Path = typer.Option(..., "--out", help="File to write (.npz)."),
    max_bytes: int | None = typer.Option(
        None,
        help="Refuse when the dense (S, 4, S) array needs more bytes "
        "(default: half the available memory).",
    ),
    truth: str | None = typer.Option(None, help=TRUTH_HELP + " Used by --model true."),
    rewards: str = rewards_option(),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary."),
):
    """Write a model as dense arrays for other MDP libraries (a NumPy .npz, no pickle).

    States: the learnable states in ascending id, then one absorbing state for all terminals
    (reward 0, loops on itself). quantecon: R (S, A), Q (S, A, S), beta, for
    DiscreteDP(R, Q, beta). mdptoolbox: P (A, S, S), R (S, A), discount. npz: transitions
    (S, A, S), rewards (S, A). Every file also holds gamma, state_ids (-1 for the absorbing
    state), absorbing, start, actions and meta (JSON). R holds the rewards orl plans with (the
    world's, or with --rewards data estimated from the reward column). The dense float64 array has
    8 * S * 4 * S bytes: an export that needs more than --max-bytes is refused (exit 2).

    \b
    Example: orl export runs/d1 --model true --to quantecon --out runs/d1/mdp.npz
    """
    from orl_cli.planning.export import write_export

    if max_bytes is not None and max_bytes < 1:  # 0 or -1 would refuse every export
        raise OrlError(
            f"--max-bytes {max_bytes}: give a positive number of bytes, or leave it out for "
            "half the available memory"
        )
    ds, probs, _, planned_rewards, origin = _dataset_and_model(directory, model, truth, rewards)
    check_writable(out_file)  # before the dense arrays are built
    origin["rewards"] = rewards_text(planned_rewards)
    mdp = write_export(out_file, ds.world, probs, to, max_bytes, planned_rewards, origin)
    info = {
        "format": to,
        "states": mdp.n_states,
        "absorbing": mdp.absorbing,
        "start": mdp.start,
        "out": str(out_file),
    }
    if as_json:
        print(json_text(info))
        return
    out.print(
        f"wrote the {to} export of model {model} to {out_file}: {mdp.n_states} states "
        f"(absorbing {mdp.absorbing}, S at {mdp.start}), {len(mdp.actions)} actions",
        highlight=False,
        soft_wrap=True,
    )


@app.command("compare")
@user_errors
def compare_cmd(
    directory: Path = typer.Argument(
        ..., help="Dataset directory (from 'orl data' or by hand).", metavar="DIR"
    ),
    methods: list[str] = typer.Option(
        ...,
        "--method",
        "-m",
        metavar="METHOD",
        help=f"A method to fit; repeat for several ({VALID_FORMS}).",
    ),
    truth: str | None = typer.Option(None, help=TRUTH_HELP),
    seed: int = typer.Option(0, help="Seed of EM restarts and CV folds."),
    planner: str = typer.Option("policy-iteration", help="policy-iteration or value-iteration."),
    rewards: str = rewards_option(),
    ties: str = ties_option(),
    tie_seed: int | None = tie_seed_option(),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
):
    """Fit several methods on one dataset and print one table.

    Per method: KL, true value and optimal value against the truth (where one is known), the
    held-out log-likelihood by 5-fold CV (always), the value under its own model, the chosen
    parameters and the fit time.

    \b
    Example: orl compare runs/d1 -m "Comp(CV)" -m "Sim(CV)" -m "Single task"
    """
    from orl_cli.datasets.dataset import load_dataset
    from orl_cli.datasets.truth import check_support, resolve_truth
    from orl_cli.experiments.compare import compare
    from orl_cli.planning.solve import PLANNERS

    if planner not in PLANNERS:
        raise OrlError(f"unknown planner {planner!r}: use one of {', '.join(PLANNERS)}")
    check_seed(seed, "--seed")
    rule = tie_rule(ties, tie_seed)
    ds = load_dataset(directory)
    p_true, where = resolve_truth(directory, ds.world, truth)
    check_support(ds, p_true, f"the truth ({where})")
    rows = compare(
        ds,
        methods,
        seed=seed,
        truth=p_true,
        planner=planner,
        ties=rule[0],
        tie_seed=rule[1],
        rewards=rewards,
    )
    if as_json:
        summary = {
            "truth": where,
            "n": ds.n,
            "rewards": rewards,
            **rule_info(*rule),
            "methods": rows,
        }
        print(json_text(summary))
        return
    from rich.table import Table

    table = Table(title=f"{directory}: {ds.n} transitions, truth: {where}{rule_suffix(*rule)}")
    cols = ["method", "KL", "value", "CV log-lik", "value (own model)", "params", "fit s"]
    for c in cols:
        table.add_column(c, justify="left" if c in ("method", "params") else "right")
    for r in rows:
        table.add_row(
            Text(r["method"]),
            f"{r['kl']:.4f}" if "kl" in r else "-",
            f"{r['value']:.4f}" if "value" in r else "-",
            f"{r['cv_loglik']:.4f}",
            f"{r['model_value']:.4f}",
            Text(params_text(r["params"])),
            f"{r['fit_seconds']:.3f}",
        )
    out.print(table)
    if p_true is not None:
        out.print(f"optimal value {rows[0]['optimal_value']:.4f}", highlight=False)


def fit_line(info: dict) -> str:
    """``orl fit``'s summary line of its JSON summary ``info``: method, parameters as JSON,
    data, time, EM status where there is EM, and the model file."""
    em = ""
    if info["n_iter"] is not None:
        state = "converged" if info["converged"] else "did not converge"
        em = f", EM {state} in {info['n_iter']} iterations (lower bound {info['lower_bound']:.4f})"
    return (
        f"{info['method']} {json.dumps(info['params'])} fitted on {info['n']} transitions in "
        f"{info['fit_seconds']:.3f} s{em} -> {info['out']}"
    )
