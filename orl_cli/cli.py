"""The ``orl`` command line: a thin layer over the library (no math here).

Library errors (``OrlError``) become one-line messages on stderr with exit status 2.
"""

from __future__ import annotations

import functools
import json
import sys
import time
import warnings
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.text import Text

from . import __version__
from .cli_io import (
    PipeSafeConsole,
    busy,
    check_paths,
    path_option,
    quiet_stdout,
    run_console_script,
)
from .cli_ties import rule_info, rule_suffix, tie_rule, tie_seed_option, ties_option
from .errors import OrlError
from .labels import VALID_FORMS, params_text
from .limits import check_seed
from .plaintext import printable

app = typer.Typer(
    help="Observational RL: estimate transition models by sharing data between regions with "
    "similar observations, plan with them, and reproduce the paper's experiments.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # plain Click help: flags without types, paragraphs kept whole
)
world_app = typer.Typer(
    help="Show or make grid worlds.", no_args_is_help=True, rich_markup_mode=None
)
app.add_typer(world_app, name="world")
gym_app = typer.Typer(
    help="Gymnasium grid environments as orl worlds (needs orl[gym]).",
    no_args_is_help=True,
    rich_markup_mode=None,
)
app.add_typer(gym_app, name="gym")


out = PipeSafeConsole()
err = Console(stderr=True)

CELL_STYLE = {
    "#": "bold white on grey30",
    ".": "black on white",
    "~": "black on cyan",
    "S": "bold black on green",
    "G": "bold black on yellow",
}


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Library warnings as one ``warning: ...`` line on stderr (no source line)."""
    err.print(
        f"[yellow]warning:[/yellow] {escape(printable(message))}", highlight=False, soft_wrap=True
    )


def user_errors(fn):
    """Turn library errors into a one-line message and exit status 2 (no traceback), and
    library warnings into one-line ``warning:`` messages.

    The message is printed as plain text (no markup, no control characters: it may quote
    a file's data or path), and every path argument must be valid UTF-8 before the command
    runs (pyarrow cannot open other names).
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            check_paths(kwargs)
            with warnings.catch_warnings():
                warnings.showwarning = _show_warning
                return fn(*args, **kwargs)
        except OrlError as exc:
            err.print(
                f"[red]error:[/red] {escape(printable(exc))}", highlight=False, soft_wrap=True
            )
            raise typer.Exit(2) from None
        except BrokenPipeError:  # the reader has all it wanted (orl run --list | head -1)
            quiet_stdout()

    return wrapper


def _version(value: bool):
    if value:
        print(f"orl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
):
    pass


def _world(
    layout: Path | None,
    random_size: int | None,
    layout_seed: int,
    gamma: float | None,
    fail_slippery: float | None,
    fail_normal: float | None,
):
    from .worlds import World, load_world, random_layout

    if layout is not None and random_size is not None:
        raise OrlError("give either a world file or --random-size, not both")
    check_seed(layout_seed, "--layout-seed")
    if random_size is not None:
        return World(
            random_layout(random_size, layout_seed),
            0.99 if gamma is None else gamma,
            0.8 if fail_slippery is None else fail_slippery,
            0.15 if fail_normal is None else fail_normal,
            name=f"random-{random_size}-{layout_seed}",
        )
    return load_world(layout, gamma, fail_slippery, fail_normal)


TRUTH_HELP = (
    "True model: a model file, 'world' (the dataset world's dynamics) or 'none' (unknown); "
    "default: the dataset's truth.parquet if any, else 'world'."
)
WORLD_HELP = (
    "World file: a layout (.txt), a world TOML or a world.json (default: the paper-like map)."
)
GAMMA_HELP = "Discount factor (default: the world file's, 0.99 for layouts)."
FAIL_S_HELP = "Failure probability on slippery cells (layouts; default 0.8)."
FAIL_N_HELP = "Failure probability on normal cells (layouts; default 0.15)."


def _cell_styles(world) -> dict[str, str]:
    if not world.is_terrain_world:
        return CELL_STYLE
    from .figures import terrain_colours

    styles = {}
    for t, colour in zip(world.terrain_set, terrain_colours(world), strict=True):
        styles[t.char] = f"bold black on {colour}" if t.start else f"black on {colour}"
    return styles


def _render(world) -> Text:
    styles = _cell_styles(world)
    text = Text()
    for row in world.layout:
        for ch in row:
            text.append(f" {ch} ", style=styles[ch])
        text.append("\n")
    return text


def _legend(world) -> str:
    if not world.is_terrain_world:
        return "legend: grey edge, white normal, cyan slippery, S start, G goal"
    counts = world.terrain_counts()
    return "terrains: " + ", ".join(
        f"{t.char} {t.name} ({counts[t.name]})" for t in world.terrain_set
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
    from .metrics import optimal_value

    w = _world(layout, random_size, layout_seed, gamma, fail_slippery, fail_normal)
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
        from .figures import save_figure, world_figure

        save_figure(world_figure(w), png)
        err.print(f"wrote {png}", highlight=False)
    if as_json:
        print(json.dumps(info, indent=2))
        return
    out.print(_render(w), end="")
    out.print(escape(_legend(w)), highlight=False)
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
    from .worlds import random_layout

    check_seed(seed, "--seed")
    rows = random_layout(size, seed, slippery_fraction)
    text = "\n".join(rows) + "\n"
    if out_file is None:
        sys.stdout.write(text)
        return
    _write_text_atomic(out_file, text)
    err.print(f"wrote {out_file}")


def _classes(obs_means: str | None, obs_std: float | None):
    """The Gaussian observation classes the options ask for, or None for the default."""
    if obs_means is None and obs_std is None:
        return None
    from .observations import GaussianClasses, parse_means

    default = GaussianClasses()
    means = parse_means(obs_means) if obs_means is not None else default.means
    return GaussianClasses(means, default.std if obs_std is None else obs_std)


def _gym_kwargs(map_name: str | None, slippery: bool | None) -> dict:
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
    from .gym_import import world_from_gym
    from .worlds import world_to_toml

    w = world_from_gym(env_id, gamma=gamma, **_gym_kwargs(map_name, slippery))
    _write_text_atomic(out_file, world_to_toml(w))
    err.print(f"wrote {out_file} ({w.height}x{w.width}, {w.n_learnable} learnable states)")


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
        None, help="Std of the Gaussian observation classes (paper's world; default 0.5)."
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
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
):
    """Sample N transitions with observations: uniformly over learnable state-action pairs
    (the paper's), or in episodes from S (--collect random-walk or epsilon-greedy).

    Writes DIR/world.json, transitions.parquet, observations.parquet, regions.parquet
    (schemas in docs/formats.md). With --from-gym the transitions and their rewards come from
    the Gymnasium environment itself, put in each drawn pair's state. --regions groups the
    pairs into observed regions other than one per state (paper section 3.2).

    \b
    Example: orl data --out runs/d1 --obs-dim 2 -n 200 --seed 1 --collect random-walk
    """
    from .collect import collector
    from .datasets import sample_dataset, save_dataset
    from .regions import RegionLayout

    grouping = RegionLayout.parse(regions) if regions is not None else None
    if n < 0:
        raise OrlError(f"-n {n}: the number of transitions must be non-negative")
    gather = collector(collect, epsilon)
    check_seed(seed, "--seed")
    if from_gym is not None:
        if layout is not None or random_size is not None:
            raise OrlError("--from-gym makes its own world: leave out --world and --random-size")
        if collect != "uniform":
            raise OrlError("--collect goes with orl's worlds: leave it out with --from-gym")
        from .gym_import import gym_dataset

        kwargs = _gym_kwargs(map_name, slippery)
        g = 0.99 if gamma is None else gamma
        ds = gym_dataset(from_gym, n, seed, obs_dim, obs_kind, gamma=g, regions=grouping, **kwargs)
    else:
        if map_name is not None or slippery is not None:
            raise OrlError("--map-name and --slippery go with --from-gym")
        w = _world(layout, random_size, layout_seed, gamma, fail_slippery, fail_normal)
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
        print(json.dumps(info, indent=2))
        return
    err.print(
        f"wrote {ds.n} transitions{how}, {len(ds.observations)} regions "
        f"({obs_dim}-D {obs_kind}){f', {free} pairs in no region' if free else ''} to {out_dir}"
    )


@app.command("fit")
@user_errors
def fit(
    directory: Path = typer.Argument(
        ..., help="Dataset directory (from 'orl data').", metavar="DIR"
    ),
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
    import time

    from .datasets import load_dataset
    from .estimators import fit_dataset, fit_line, fit_summary, parse_method
    from .modelfile import write_model

    check_seed(seed, "--seed")
    if len(methods) > 1:
        raise OrlError(
            "orl fit fits one method (-m given more than once): use 'orl compare DIR -m A -m B' "
            "to fit several on one dataset"
        )
    m = parse_method(methods[0])
    ds = load_dataset(directory)
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught, busy(err, ds.world, f"fitting {m.label}"):
        warnings.simplefilter("always")
        probs, est = fit_dataset(ds, m, seed=seed)
    seconds = time.perf_counter() - t0
    params = est.chosen_params()
    write_model(out_file, ds.world, probs, m.label, params)
    for w in caught:
        err.print(f"[yellow]warning:[/yellow] {escape(str(w.message))}", highlight=False)
    info = {"method": m.label, "params": params, **fit_summary(est)}
    info.update({"n": ds.n, "fit_seconds": seconds, "out": str(out_file)})
    if as_json:
        print(json.dumps(info, indent=2))
        return
    out.print(fit_line(info), highlight=False, soft_wrap=True)


def _dataset_and_model(directory: Path, model: str, truth: str | None):
    """What eval, plan and export take: the dataset, the probabilities of ``--model`` (``true``:
    the truth), the truth (None: unknown), the estimated rewards (None: the world's) and where
    the model and the truth come from (model, truth, method, params)."""
    from .compare import resolve_truth
    from .datasets import load_dataset
    from .modelfile import read_model
    from .rewards import estimate_rewards

    ds = load_dataset(directory)
    p_true, where = resolve_truth(directory, ds.world, truth)
    origin: dict = {"model": model, "truth": where}
    if model == "true":
        if p_true is None:
            raise OrlError("--model true needs a truth: leave out --truth none")
        probs = p_true
    else:
        probs, meta = read_model(path_option(model, "--model"), ds.world)
        origin.update({k: meta[k] for k in ("method", "params") if k in meta})
    return ds, probs, p_true, estimate_rewards(ds), origin


@app.command("eval")
@user_errors
def evaluate(
    directory: Path = typer.Argument(
        ..., help="Dataset directory (from 'orl data').", metavar="DIR"
    ),
    model: str = typer.Option("true", help="'true' or a model file from 'orl fit'."),
    truth: str | None = typer.Option(None, help=TRUTH_HELP),
    planner: str = typer.Option("policy-iteration", help="policy-iteration or value-iteration."),
    seed: int = typer.Option(0, help="Seed of the CV folds (when there is no truth)."),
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
    from .compare import cv_loglik
    from .metrics import evaluate_model, model_value
    from .planning import PLANNERS
    from .policy import plan_policy

    if planner not in PLANNERS:
        raise OrlError(f"unknown planner {planner!r}: use one of {', '.join(PLANNERS)}")
    check_seed(seed, "--seed")
    rule = tie_rule(ties, tie_seed)
    ds, probs, p_true, rewards, info = _dataset_and_model(directory, model, truth)
    info["rewards"] = "estimated from the data" if rewards is not None else "the world's"
    info.update(rule_info(*rule))
    with busy(err, ds.world, "planning on the model and on the truth"):
        if p_true is not None:
            info.update(evaluate_model(ds.world, probs, planner, p_true, rewards, *rule))
        info["model_value"] = model_value(ds.world, probs, planner, rewards, *rule)
    if p_true is None and "method" in info:
        info["cv_loglik"] = cv_loglik(ds, info["method"], seed)
    if as_json:
        policy = plan_policy(ds.world, probs, planner, rewards, None, *rule)
        info["policy"] = policy.action_names()
        print(json.dumps(info, indent=2))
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
    directory: Path = typer.Argument(
        ..., help="Dataset directory (from 'orl data').", metavar="DIR"
    ),
    model: str = typer.Option("true", help="'true' (the truth) or a model file from 'orl fit'."),
    out_file: Path = typer.Option(..., "--out", help="Policy file to write (Parquet)."),
    png: Path | None = typer.Option(
        None, "--png", help="Also draw the policy: arrows, value as colour (.png or .pdf)."
    ),
    truth: str | None = typer.Option(None, help=TRUTH_HELP),
    planner: str = typer.Option("policy-iteration", help="policy-iteration or value-iteration."),
    ties: str = ties_option(),
    tie_seed: int | None = tie_seed_option(),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary."),
):
    """Plan the greedy policy on a model and write it: one row (state, action, value) per
    learnable state, value being the policy's exact value under that model.

    Rewards are the world's, or estimated from the dataset's reward column (as 'orl eval').
    The summary also gives the policy's value from S on the truth, where one is known.

    \b
    Example: orl plan runs/d1 --model true --out runs/d1/policy.parquet --png runs/d1/policy.png
    """
    from .policy import check_figure_path, draw_policy, plan_policy, policy_value_on, write_policy

    if png is not None:
        check_figure_path(png)  # before any work
    rule = tie_rule(ties, tie_seed)
    ds, probs, p_true, rewards, origin = _dataset_and_model(directory, model, truth)
    origin["rewards"] = "estimated from the data" if rewards is not None else "the world's"
    policy = plan_policy(ds.world, probs, planner, rewards, origin, *rule)
    write_policy(out_file, ds.world, policy)
    if png is not None:
        label = origin.get("method", "the true model" if model == "true" else model)
        title = f"greedy policy planned on {label}: value from S {policy.start_value:.4f}"
        draw_policy(png, ds.world, policy, title)
    true_value = None if p_true is None else policy_value_on(ds.world, p_true, policy)
    info = {
        **policy.meta,
        "model_value": policy.start_value,
        "value": true_value,
        "out": str(out_file),
        "png": None if png is None else str(png),
    }
    if as_json:
        print(json.dumps(info, indent=2))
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
    directory: Path = typer.Argument(
        ..., help="Dataset directory (from 'orl data').", metavar="DIR"
    ),
    model: str = typer.Option("true", help="'true' (the truth) or a model file from 'orl fit'."),
    to: str = typer.Option(..., "--to", help="quantecon, mdptoolbox or npz."),
    out_file: Path = typer.Option(..., "--out", help="File to write (.npz)."),
    max_bytes: int | None = typer.Option(
        None,
        help="Refuse when the dense (S, 4, S) array needs more bytes "
        "(default: half the available memory).",
    ),
    truth: str | None = typer.Option(None, help=TRUTH_HELP + " Used by --model true."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary."),
):
    """Write a model as dense arrays for other MDP libraries (a NumPy .npz, no pickle).

    States: the learnable states in ascending id, then one absorbing state for all terminals
    (reward 0, loops on itself). quantecon: R (S, A), Q (S, A, S), beta, for
    DiscreteDP(R, Q, beta). mdptoolbox: P (A, S, S), R (S, A), discount. npz: transitions
    (S, A, S), rewards (S, A). Every file also holds gamma, state_ids (-1 for the absorbing
    state), absorbing, start, actions and meta (JSON). R holds the rewards orl plans with (the
    world's, or estimated from a reward column). The dense float64 array has
    8 * S * 4 * S bytes: an export that needs more than --max-bytes is refused (exit 2).

    \b
    Example: orl export runs/d1 --model true --to quantecon --out runs/d1/mdp.npz
    """
    from .export import write_export

    ds, probs, _, rewards, origin = _dataset_and_model(directory, model, truth)
    origin["rewards"] = "estimated from the data" if rewards is not None else "the world's"
    mdp = write_export(out_file, ds.world, probs, to, max_bytes, rewards, origin)
    info = {
        "format": to,
        "states": mdp.n_states,
        "absorbing": mdp.absorbing,
        "start": mdp.start,
        "out": str(out_file),
    }
    if as_json:
        print(json.dumps(info, indent=2))
        return
    out.print(
        f"wrote the {to} export of model {model} to {out_file}: {mdp.n_states} states "
        f"(absorbing {mdp.absorbing}, S at {mdp.start}), 4 actions",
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
    from .compare import compare, resolve_truth
    from .datasets import load_dataset
    from .planning import PLANNERS

    if planner not in PLANNERS:
        raise OrlError(f"unknown planner {planner!r}: use one of {', '.join(PLANNERS)}")
    check_seed(seed, "--seed")
    rule = tie_rule(ties, tie_seed)
    ds = load_dataset(directory)
    p_true, where = resolve_truth(directory, ds.world, truth)
    rows = compare(
        ds, methods, seed=seed, truth=p_true, planner=planner, ties=rule[0], tie_seed=rule[1]
    )
    if as_json:
        summary = {"truth": where, "n": ds.n, **rule_info(*rule), "methods": rows}
        print(json.dumps(summary, indent=2))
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


@app.command("run")
@user_errors
def run(
    specs: list[str] = typer.Argument(
        None,
        help="Spec files or shipped names (see --list), run one after another.",
        metavar="[SPEC]...",
    ),
    results: Path = typer.Option(Path("results/paper"), help="Result store directory."),
    runs: int | None = typer.Option(None, help="Override the spec's run count (quick looks)."),
    ties: str | None = typer.Option(
        None,
        "--ties",
        metavar="first|random",
        help="Override the spec's tie rule of the planned policies ('ties' key): first or "
        "random (seeded per run). Another rule is another fingerprint: give another --results.",
    ),
    jobs: int = typer.Option(1, "--jobs", "-j", help="Parallel workers."),
    backend: str = typer.Option("loky", help="loky (local joblib) or dask."),
    scheduler: str | None = typer.Option(
        None,
        help="Dask scheduler tcp://HOST:PORT, or tls://HOST:PORT with TLS set in dask's config "
        "(needs --backend dask; default: a local cluster on 127.0.0.1, one for all the specs; "
        "with a scheduler its workers set the parallelism, not --jobs).",
    ),
    run_id: str = typer.Option("main", help="Keep results of a changed spec apart."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    list_specs: bool = typer.Option(False, "--list", help="List the shipped specs and exit."),
    as_json: bool = typer.Option(
        False, "--json", help="Print what each sweep did (or, with --list, the specs) as JSON."
    ),
):
    """Run experiment sweeps into a resumable Parquet result store.

    One task = (obs_dim, N, run): one dataset, every method fitted and evaluated. Finished
    tasks are never recomputed: rerun the same command to resume after Ctrl-C. Several specs
    run one after another in one process (the workers stay warm between them; with
    --backend dask, one cluster serves them all).

    \b
    Example: orl run paper-2d paper-10d fig3a fig3b --results results/paper --jobs 2
    """
    from .experiments import load_specs, shipped_specs
    from .sweep import Terminated, sigterm_as_interrupt, stop_workers

    if list_specs and as_json:
        rows = [
            {"file": str(p), "experiments": [v.name for v in load_specs(p)]}
            | {"tasks": sum(len(v.tasks()) for v in load_specs(p))}
            for p in shipped_specs()
        ]
        print(json.dumps(rows, indent=2))
        return
    if list_specs:
        for path in shipped_specs():
            variants = load_specs(path)
            s, tasks = variants[0], sum(len(v.tasks()) for v in variants)
            kinds = f", {len(variants)} variants" if len(variants) > 1 else ""
            out.print(
                f"{path.stem:10s} {tasks:4d} tasks, {len(s.methods)} methods{kinds}  "
                f"{s.description}  ({path})",
                highlight=False,
                markup=False,
            )
        return
    if not specs:
        raise OrlError("give a spec (file or shipped name), or --list to see them")
    options = dict(run_id=run_id, jobs=jobs, backend=backend, scheduler=scheduler)
    try:
        with sigterm_as_interrupt():  # SIGTERM as Ctrl-C, from here on
            # all valid before any runs
            if ties is not None:
                tie_rule(ties, None)  # a bad value: the --ties error, before any spec is read
            sweeps = [s.with_runs(runs).with_ties(ties) for name in specs for s in load_specs(name)]
            done = _run_specs(sweeps, results, quiet or as_json, options)
            stop_workers()  # now, not at exit: an exit with no worker left is over at once
        if as_json:
            print(json.dumps({"results": str(results), "sweeps": done}, indent=2))
    except KeyboardInterrupt as exc:  # outside a sweep (which reports its own)
        err.print(
            f"interrupted: the finished tasks are stored in {results}; run the same command "
            "again to resume",
            markup=False,
            soft_wrap=True,
        )
        raise typer.Exit(143 if isinstance(exc, Terminated) else 130) from None


def _run_specs(sweeps, results, quiet, options):
    """Every spec checked (options, sizes, store) before the first one runs, then each."""
    from .cluster import cluster_for
    from .store import ResultStore
    from .sweep import check_sweeps

    check_sweeps(sweeps, options["jobs"], options["backend"], options["scheduler"])
    store = ResultStore(results)
    for sp in sweeps[1:]:  # a store problem of a later spec must not wait for the earlier
        store.check(sp, options["run_id"])  # sweeps (the first one is checked as it opens)
    # one dask cluster for all the specs, started by the first with work, closed once
    with cluster_for(options["backend"], options["jobs"], options["scheduler"]) as cluster:
        return [_run_one(sp, store, results, quiet, cluster=cluster, **options) for sp in sweeps]


def _run_one(sp, store, results, quiet, **options):
    """One spec's sweep with its progress bar; Ctrl-C exits 130 saying how to resume."""
    from .sweep import SweepInterrupted, run_sweep

    progress, bar = _progress(quiet, sp.name)
    t0 = time.perf_counter()
    try:
        with progress:
            rep = run_sweep(
                sp,
                store,
                on_start=lambda total, skipped: progress.update(
                    bar, total=total, completed=skipped
                ),
                on_task=lambda key: _tick(progress, bar, t0),
                **options,
            )
    except SweepInterrupted as exc:
        r = exc.report
        err.print(
            f"interrupted: {r.skipped + r.computed + r.by_others}/{r.total} tasks of {sp.name} "
            f"are stored in {results}; run the same command again to resume",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
        raise typer.Exit(128 + int(r.signal)) from None  # 130 after Ctrl-C, 143 after SIGTERM
    seconds = time.perf_counter() - t0
    others = f", {rep.by_others} by another orl run" if rep.by_others else ""
    grown = f" ({rep.grown} stored ones given new methods)" if rep.grown else ""
    err.print(
        f"{sp.name}: {rep.computed} tasks computed{grown}, {rep.skipped} already stored{others} "
        f"(of {rep.total}) in {seconds:.1f} s -> {results}",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    return {
        "experiment": sp.name,
        "total": rep.total,
        "computed": rep.computed,
        "grown": rep.grown,
        "rows": rep.rows,
        "skipped": rep.skipped,
        "by_others": rep.by_others,
        "seconds": seconds,
    }


def _tick(progress, bar, t0):
    """One task finished: advance the bar and show the rate of this session's tasks."""
    progress.advance(bar)
    task = progress.tasks[bar]
    task.fields["done_here"] = task.fields.get("done_here", 0) + 1
    rate = task.fields["done_here"] / max(time.perf_counter() - t0, 1e-9)
    progress.update(bar, rate=f"{rate:.2f} tasks/s")


def _progress(quiet: bool, name: str, status: str = "{task.fields[rate]}", total=None, **fields):
    """A rich progress bar on stderr: name, bar, done/total, ``status`` (a format of the
    task's ``fields``), elapsed time and ETA."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    progress = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(status),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=err,
        disable=quiet,
        transient=False,
    )
    bar = progress.add_task(name, total=total, **(fields or {"rate": ""}))
    return progress, bar


@app.command("results")
@user_errors
def results_summary(
    results: Path = typer.Argument(..., help="Result store directory.", metavar="STORE"),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
    verify: bool = typer.Option(
        False, "--verify", help="Read every task file whole, not only its footer (slower)."
    ),
):
    """Summarise a result store: experiments, tasks done/total, methods.

    A task counts as done if its file's footer reads; --verify also reads its data, so a file
    with damaged data pages is listed as unusable.

    \b
    Example: orl results results/paper --verify
    """
    from .store import ResultStore

    store = ResultStore(results)
    if not store.manifest_path.exists():
        raise OrlError(f"{results} is not a result store (no manifest.json): run 'orl run' first")
    rows = store.summary(verify=verify)
    for message in (m for r in rows for m in r["unusable"]):  # not counted as done
        err.print(f"[yellow]warning:[/yellow] {escape(message)}", highlight=False, soft_wrap=True)
    if as_json:
        print(json.dumps(rows, indent=2))
        return
    from rich.table import Table

    table = Table(title=f"result store {results}")
    for col in ("experiment", "run id", "tasks", "methods"):
        table.add_column(col)
    for r in rows:  # data from the manifest: plain text, never markup
        cells = (r["experiment"], r["run_id"], f"{r['done']}/{r['total']}", ", ".join(r["methods"]))
        table.add_row(*(Text(printable(c)) for c in cells))
    out.print(table)


def _write_text_atomic(path: Path, text: str) -> None:
    from .datasets import write_text_atomic

    try:
        write_text_atomic(path, text)
    except OSError as exc:
        raise OrlError(f"cannot write {path}: {exc.strerror}") from None


@app.command("report")
@user_errors
def report_cmd(
    results: Path = typer.Argument(..., help="Result store directory.", metavar="STORE"),
    fmt: str | None = typer.Option(
        None,
        "--format",
        help="terminal, md or latex (default: each --out file's by its suffix, .md or .tex).",
    ),
    out_files: list[Path] = typer.Option(
        [], "--out", help="Write the report to this file; repeat for several files."
    ),
    paper: Path | None = typer.Option(
        None, help="Published tables CSV (default: data/paper/published_tables.csv)."
    ),
    no_paper: bool = typer.Option(False, "--no-paper", help="Do not compare with the paper."),
    test: str = typer.Option("paired", help="Bolding test: paired (over runs) or welch."),
    alpha: float = typer.Option(0.001, help="Significance level of the bolding test."),
    bootstrap: bool = typer.Option(False, help="Add percentile bootstrap 95% CIs of the mean."),
    all_methods: bool = typer.Option(
        False, "--all-methods", help="Also show methods the paper leaves out of Tables 2 and 4."
    ),
    paper_std: bool = typer.Option(
        False, "--paper-std", help="Show the paper's std beside its mean: (paper 0.375 ± 0.065)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the tables and claims as JSON."),
    show: bool = typer.Option(
        False, "--show", help="With --out: print the report to the terminal as well."
    ),
):
    """Tables 1-4 of the paper (and one per other experiment and metric) from a result store.

    Cells are mean ± std over runs; bold marks the best method of each column and those not
    significantly different from it; the paper's figures are shown beside ours.

    \b
    Example: orl report results/paper --out tables.md --out tables.tex
    """
    from .claims import claims_text
    from .render import FORMATS, format_of, render, terminal_renderables
    from .report import report_bundle

    if fmt is not None and fmt not in FORMATS:
        raise OrlError(f"unknown format {fmt!r}: use one of {', '.join(FORMATS)}")
    if no_paper and paper is not None:
        raise OrlError("give either --paper CSV or --no-paper, not both")
    tables, df, manifest, published = report_bundle(
        results,
        test=test,
        alpha=alpha,
        bootstrap=bootstrap,
        paper=False if no_paper else paper,
        all_methods=all_methods,
        paper_std=paper_std,
    )

    if as_json:
        from .claims import claims_json
        from .render import tables_json

        blob = {"tables": tables_json(tables), **claims_json(df, manifest, published, alpha, test)}
        print(json.dumps(blob, indent=2))
        return

    def extra(f: str) -> str:
        text = claims_text(df, manifest, published, f, alpha, test)
        return "\n" + text if text else ""

    for out_file in out_files:
        f = fmt or format_of(out_file)
        _write_text_atomic(out_file, render(tables, f) + extra(f))
        err.print(f"wrote {len(tables)} tables to {out_file}", highlight=False)
    if out_files and not show:
        return
    fmt = None if out_files else fmt  # --show prints for the terminal, whatever the files
    if fmt in (None, "terminal") and not out.is_terminal:  # piped: full width, no wrapping
        sys.stdout.write(render(tables, "terminal") + extra("terminal"))
    elif fmt in (None, "terminal"):
        for r in terminal_renderables(tables, marker=out.color_system is None):
            out.print(r)
        text = extra("terminal")
        if text:
            out.print(Text(text))
    else:
        sys.stdout.write(render(tables, fmt) + extra(fmt))


@app.command("figures")
@user_errors
def figures_cmd(
    results: Path = typer.Argument(..., help="Result store directory.", metavar="STORE"),
    out_dir: Path = typer.Option(..., "--out", help="Directory to write the figures into."),
    fmt: str = typer.Option("png", "--format", help="png or pdf."),
    seed: int = typer.Option(0, help="Seed of the observations drawn for figure 2."),
):
    """Figures 1, 2, 3(a) and 3(b) of the paper; 3(a)/3(b) need the fig3a/fig3b experiments.

    \b
    Example: orl figures results/paper --out figures --format pdf
    """
    from .figures import make_figures

    check_seed(seed, "--seed")
    rep = make_figures(results, out_dir, fmt=fmt, seed=seed)
    for note in rep.notes:
        err.print(f"note: {escape(note)}", highlight=False, soft_wrap=True)
    for path in rep.written:
        out.print(f"wrote {path}", highlight=False, soft_wrap=True)


from . import cli_learn  # noqa: E402, F401  (registers 'orl learn' on app)


def main():
    """The ``orl`` console script (see ``cli_io.run_console_script``)."""
    run_console_script(app)
