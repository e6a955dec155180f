"""``orl learn``: one online agent from the command line (a thin layer over ``online/agent.py``).

Registered on the ``orl`` app (``app.py``) when the cli package is imported; the progress bar,
world options and error handling are the other commands' (``app.py``).
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from orl_cli.errors import OrlError
from orl_cli.labels import VALID_FORMS
from orl_cli.utils.limits import check_seed

from .app import (
    FAIL_N_HELP,
    FAIL_S_HELP,
    GAMMA_HELP,
    WORLD_HELP,
    app,
    err,
    out,
    progress_bar,
    user_errors,
    warn,
    world_from_options,
)
from .ties import tie_rule


@app.command("learn")
@user_errors
def learn(
    world_file: Path | None = typer.Option(None, "--world", "--layout", help=WORLD_HELP),
    random_size: int | None = typer.Option(None, help="Use a seeded random KxK layout."),
    layout_seed: int = typer.Option(0, help="Seed of the random layout."),
    gamma: float | None = typer.Option(None, help=GAMMA_HELP),
    fail_slippery: float | None = typer.Option(None, help=FAIL_S_HELP),
    fail_normal: float | None = typer.Option(None, help=FAIL_N_HELP),
    obs_dim: int = typer.Option(2, help="Observation dimension."),
    obs_kind: str = typer.Option("gaussian", help="gaussian or discrete observations."),
    method: str = typer.Option(
        "Comp(CV)", "--method", "-m", help=f"Method: {VALID_FORMS}, or true (the true model)."
    ),
    strategy: str = typer.Option(
        "optimistic",
        help="greedy, epsilon-greedy, optimistic (R-MAX) or posterior-sampling (approximate "
        "PSRL: a Dirichlet per region around its shared counts, exact for Single task only).",
    ),
    steps: int = typer.Option(5000, help="Interaction budget (steps)."),
    refit_every: int = typer.Option(100, help="Steps between refits (and replans)."),
    checkpoint_every: int = typer.Option(100, help="Steps between recorded checkpoints."),
    max_episode_steps: int = typer.Option(1000, help="Step cap of an episode (then back to S)."),
    known_count: float = typer.Option(5.0, help="optimistic: effective samples to know a pair."),
    epsilon: float = typer.Option(0.3, help="epsilon-greedy: epsilon at step 0."),
    epsilon_end: float = typer.Option(0.02, help="epsilon-greedy: epsilon after the decay."),
    epsilon_decay: int = typer.Option(2000, help="epsilon-greedy: steps of the linear decay."),
    warm_start: bool = typer.Option(True, help="Warm-start EM refits from the previous fit."),
    cold_every: int = typer.Option(5, help="With warm starts, every k-th refit is cold."),
    seed: int = typer.Option(0, help="Seed of observations, world answers and the agent."),
    dataset: Path | None = typer.Option(
        None,
        "--dataset",
        help="A dataset directory: the agent acts in its world and sees its observations "
        "(e.g. from orl data --from-csv --observations); its transitions are not used.",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the summary and checkpoints."),
    out_file: Path | None = typer.Option(None, "--out", help="Write the checkpoints (Parquet)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    ties: str = typer.Option(
        "first",
        "--ties",
        metavar="first|random",
        help="How the agent's plans break near-ties of Q: first (the lowest action index, "
        "'up') or random (uniform among the tied actions, seeded by --seed).",
    ),
):
    """Run one agent that collects its own data, refits its model and replans (online ORL).

    Every --refit-every steps it refits the method on all its transitions and replans; it
    acts with the strategy; every --checkpoint-every steps it records the exact value from S
    of its greedy policy on the true model. The summary gives the steps until that value
    stays within 1 % / 5 % of the optimum, the greedy policy's value gap (sum over steps of
    optimal value - that value) and the agent's own return shortfall (sum over its finished
    episodes of optimal value - the return it collected). Ctrl-C stops early and keeps what
    was recorded.

    \b
    Example: orl learn --method "Comp(CV)" --strategy optimistic --steps 5000 --seed 0
    """
    from orl_cli.online.agent import AgentConfig, check_agent, run_agent
    from orl_cli.online.exploration import EpsilonSchedule

    config = AgentConfig(
        method=method,
        strategy=strategy,
        steps=steps,
        refit_every=refit_every,
        checkpoint_every=checkpoint_every,
        max_episode_steps=max_episode_steps,
        known_count=known_count,
        epsilon=EpsilonSchedule(epsilon, epsilon_end, epsilon_decay),
        warm_start=warm_start,
        cold_every=cold_every,
        ties=tie_rule(ties, None)[0],  # the agent's tie stream comes from --seed
    )
    check_seed(seed, "--seed")
    where = {"obs_dim": obs_dim, "obs_kind": obs_kind}
    if dataset is not None:
        w, where = _dataset_world(
            dataset, world_file, random_size, gamma, fail_slippery, fail_normal
        )
        obs_dim = where["obs_dim"]
    else:
        w = world_from_options(
            world_file, random_size, layout_seed, gamma, fail_slippery, fail_normal
        )
    from orl_cli.datasets.dataset import check_obs_dim

    check_obs_dim(w, obs_dim)  # before the progress bar: the error is the only line
    check_agent(w, config, obs_dim, obs_kind, where.get("regions"))  # memory, before allocating
    if out_file is not None:
        from orl_cli.utils.atomic import check_writable

        check_writable(out_file)  # before the agent runs, not after
    progress, bar = progress_bar(
        quiet or as_json,
        f"{config.label}, {strategy}",
        "steps, value {task.fields[value]}, {task.fields[episodes]} episodes",
        total=steps,
        value="–",
        episodes=0,
    )
    with progress:
        run = run_agent(
            w,
            config,
            seed,
            **where,
            on_checkpoint=lambda cp: progress.update(
                bar, completed=cp.step, value=f"{cp.value:.3f}", episodes=cp.episodes
            ),
        )
    if out_file is not None:
        _write_checkpoints(run, out_file, obs_dim, obs_kind, seed, config.ties)
    _learn_summary(run, as_json, config.ties)
    if run.interrupted:
        err.print(f"interrupted after {run.checkpoints[-1].step} steps: the summary is partial")
        raise typer.Exit(143 if run.terminated else 130)


def _dataset_world(directory: Path, *world_options):
    """A dataset's world and the observations and regions an agent sees in it."""
    if any(v is not None for v in world_options):
        raise OrlError(
            "--dataset brings its own world: leave out --world, --random-size, --gamma, --fail-*"
        )
    from orl_cli.datasets.dataset import load_dataset

    ds = load_dataset(directory)
    obs = ds.observations
    return ds.world, {"observations": obs, "regions": ds.regions, "obs_dim": obs.shape[1]}


def _write_checkpoints(run, path: Path, obs_dim: int, obs_kind: str, seed: int, ties: str):
    from orl_cli.store.online import online_rows, online_table
    from orl_cli.utils.parquet import write_parquet_atomic

    rows = online_rows(
        run,
        experiment="learn",
        run_id="main",
        obs_kind=obs_kind,
        obs_dim=obs_dim,
        run_index=seed,
        data_seed=json.dumps([seed]),
        print_="",
    )
    try:
        meta = {b"orl.ties": ties.encode()}  # the tie rule of the agent's plans
        write_parquet_atomic(online_table(rows), path, "online-checkpoints", meta)
    except OSError as exc:
        raise OrlError(f"cannot write {path}: {exc.strerror}") from None
    err.print(f"wrote {len(rows)} checkpoints to {path}", highlight=False)


def _finite(x):
    """JSON has no NaN: None instead."""
    return None if isinstance(x, float) and x != x else x


def _learn_summary(run, as_json: bool, ties: str = "first") -> None:
    from dataclasses import asdict

    s = {**run.summary(), "ties": ties}
    if as_json:
        s["checkpoints"] = [{k: _finite(v) for k, v in asdict(c).items()} for c in run.checkpoints]
        print(json.dumps({k: _finite(v) for k, v in s.items()}, indent=2))
        return

    def when_short(pct):
        v = s[f"steps_to_{pct}pct"]
        return f"from step {v}" if v is not None else "never"

    last = run.checkpoints[-1]
    lines = (
        f"{s['method']}, {s['strategy']}: {s['steps']} steps, {s['episodes']} episodes, "
        f"{s['refits']} refits" + ("" if ties == "first" else f", ties: {ties}"),
        f"greedy value {s['final_value'] + 0.0:.4f} (optimal {s['optimal_value']:.4f}), "
        f"within 5 % {when_short(5)}, 1 % {when_short(1)}",
        f"greedy value gap {s['value_gap']:.1f} (value x steps), agent's return shortfall "
        f"{s['return_shortfall']:.1f} over {s['episodes']} episodes "
        f"({s['return_shortfall'] / max(s['episodes'], 1):.3f} per episode), return collected "
        f"{s['discounted_return']:.2f}, KL {s['final_kl']:.4f}",
        f"last fit {last.params or '{}'}; fit {s['fit_seconds']:.2f} s, plan "
        f"{s['plan_seconds']:.2f} s",
    )
    for line in lines:
        out.print(line, highlight=False)
    for w in run.warnings:
        warn(w)
