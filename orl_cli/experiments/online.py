"""Online experiment specs (``kind = "online"`` in ``data/experiments/*.toml``) and their tasks.

An online spec names the world and observations (the keys of the offline specs), the methods
(the paper's, or ``true``), the exploration strategies, the step budget and the agent's
settings. One *task* is one agent run, key ``(obs_dim, method index, strategy index, run)``;
``orl run`` stores its checkpoints (``store/online.py``) in the same resumable store as the
offline sweeps. Every agent of run r, whatever its method or strategy, has the seed
``SeedSequence([base_seed, r])``: the same observations, the same answers of the world to the
same tries (common random numbers), so methods and strategies are compared paired over runs.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.online.agent import AgentConfig, method_label, run_agent
from orl_cli.online.exploration import STRATEGIES, EpsilonSchedule
from orl_cli.store.online import online_rows
from orl_cli.store.taskfiles import ONLINE_FILES
from orl_cli.version import __version__

from .keys import (
    WORLD_KEYS,
    WorldKeys,
    check_world,
    int_key,
    int_list_key,
    number_key,
    preamble,
    seed_key,
    ties_key,
    world_keys,
)
from .offline import OPTIONAL, dataset_keys
from .userdata import user_data

ONLINE_REQUIRED = ("name", "obs_dims", "runs", "methods", "strategies", "steps", "base_seed")
ONLINE_OPTIONAL = {
    **{k: OPTIONAL[k] for k in WORLD_KEYS},  # the world and observations, as offline
    "refit_every": 100,
    "checkpoint_every": 100,
    "max_episode_steps": AgentConfig.max_episode_steps,
    "known_count": AgentConfig.known_count,
    "epsilon_start": EpsilonSchedule.start,
    "epsilon_end": EpsilonSchedule.end,
    "epsilon_decay_steps": EpsilonSchedule.decay_steps,
    "warm_start": True,
    "cold_every": AgentConfig.cold_every,
    "report_steps": [],
    "ties": "first",
    "dataset": "",
}
# presentation and the task list, not a task's numbers: left out of the fingerprint
NOT_FINGERPRINTED = ("runs", "obs_dims", "description", "source", "name", "report_steps")


@dataclass(frozen=True)
class OnlineSpec(WorldKeys):
    name: str
    obs_dims: tuple[int, ...]
    runs: int
    methods: tuple[str, ...]
    strategies: tuple[str, ...]
    steps: int
    base_seed: int
    refit_every: int = 100
    checkpoint_every: int = 100
    max_episode_steps: int = AgentConfig.max_episode_steps
    known_count: float = AgentConfig.known_count
    epsilon_start: float = EpsilonSchedule.start
    epsilon_end: float = EpsilonSchedule.end
    epsilon_decay_steps: int = EpsilonSchedule.decay_steps
    warm_start: bool = True
    cold_every: int = AgentConfig.cold_every
    report_steps: tuple[int, ...] = ()
    ties: str = "first"  # the agents' tie rule (AgentConfig.ties)

    kind = "online"
    task_files = ONLINE_FILES

    def tasks(self, runs: int | None = None) -> list[tuple[int, int, int, int]]:
        """Task keys (obs_dim, method index, strategy index, run), in a fixed order."""
        r = self.runs if runs is None else runs
        return [
            (d, i, j, k)
            for d in self.obs_dims
            for i in range(len(self.methods))
            for j in range(len(self.strategies))
            for k in range(r)
        ]

    def config(self, method: int, strategy: int) -> AgentConfig:
        return AgentConfig(
            method=self.methods[method],
            strategy=self.strategies[strategy],
            steps=self.steps,
            refit_every=self.refit_every,
            checkpoint_every=self.checkpoint_every,
            max_episode_steps=self.max_episode_steps,
            known_count=self.known_count,
            epsilon=EpsilonSchedule(self.epsilon_start, self.epsilon_end, self.epsilon_decay_steps),
            warm_start=self.warm_start,
            cold_every=self.cold_every,
            ties=self.ties,
        )

    @property
    def fingerprint(self) -> str:
        """Hash of everything that decides a task's numbers (not which tasks there are)."""
        content = asdict(self)
        for key in NOT_FINGERPRINTED:
            content.pop(key)
        if content["ties"] == "first":  # the rule of every online store before the key
            del content["ties"]
        if self.dataset:  # the observations the agents see: the dataset's content
            content["dataset"] = user_data(self.dataset)[2]
        else:
            del content["dataset"]
        world = self.world()
        content["kind"] = self.kind
        content["world"] = world.fingerprint
        content["layout"] = content["world_file"] = None
        content["gamma"], content["fail_slippery"] = world.gamma, world.fail_slippery
        content["fail_normal"] = world.fail_normal
        self.classes_in_effect(content, world)
        blob = json.dumps(content, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def observations(self) -> dict:
        """``run_agent``'s observations and regions: a dataset's own, else drawn by seed."""
        if not self.dataset:
            return {"obs_kind": self.obs_kind}
        ds = user_data(self.dataset)[0]
        return {"observations": ds.observations, "regions": ds.regions}

    def to_dict(self) -> dict:
        d = asdict(self)
        d["kind"] = self.kind
        d["version"] = __version__
        d["observation_classes"] = self.classes_record()
        return d


def report_steps(steps: int, checkpoint_every: int, chosen=None) -> tuple[int, ...]:
    """The step counts of the report's value columns: ``chosen`` (the spec's
    ``report_steps``), else 10 %, 25 %, 50 % and 100 % of the budget on the checkpoint grid."""
    if chosen:
        return tuple(int(s) for s in chosen)
    every, n = checkpoint_every, steps
    cols = {min(n, max(every, round(n * q / every) * every)) for q in (0.1, 0.25, 0.5, 1.0)}
    return tuple(sorted(cols))


def online_seed(spec: OnlineSpec, run: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([int(spec.base_seed), int(run)])


def run_online_task(spec: OnlineSpec, key) -> list[dict]:
    """One agent run of the spec; one row per checkpoint."""
    obs_dim, i, j, run = key
    ss = online_seed(spec, run)
    where = spec.observations()
    result = run_agent(spec.world(), spec.config(i, j), ss, obs_dim=obs_dim, **where)
    return online_rows(
        result,
        experiment=spec.name,
        run_id=None,  # the sweep sets it
        obs_kind=spec.obs_kind,
        obs_dim=obs_dim,
        run_index=run,
        data_seed=json.dumps(list(ss.entropy)),
        print_=spec.fingerprint,
    )


def _bool(v, key: str, path: Path) -> bool:
    if not isinstance(v, bool):
        raise OrlError(f"{path}: '{key}' must be true or false, not {v!r}")
    return v


def _names(v, key: str, path: Path, check) -> tuple[str, ...]:
    if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
        raise OrlError(f"{path}: '{key}' must be a non-empty list of names")
    try:
        names = tuple(check(x) for x in v)
    except OrlError as exc:
        raise OrlError(f"{path}: '{key}': {exc}") from None
    if len(set(names)) != len(names):
        raise OrlError(f"{path}: '{key}' names the same one twice")
    return names


def _strategy(name: str) -> str:
    if name not in STRATEGIES:
        raise OrlError(f"unknown strategy {name!r}: use one of {', '.join(STRATEGIES)}")
    return name


def load_online_spec(path: Path, raw: dict) -> OnlineSpec:
    """An online spec from its parsed TOML (``kind`` already removed); one-line errors."""
    fill = (lambda r: dataset_keys(r, path)) if "dataset" in raw else None
    d = preamble(raw, path, ONLINE_REQUIRED, ONLINE_OPTIONAL, fill=fill)
    keys = world_keys(d, raw, path)
    positive = ("runs", "steps", "refit_every", "checkpoint_every", "max_episode_steps")
    ints = {k: int_key(d[k], k, path, 1, "a positive integer") for k in (*positive, "cold_every")}
    report = d["report_steps"]
    report = int_list_key(report, "report_steps", path, 1) if report != [] else ()
    spec = OnlineSpec(
        **keys,
        name=d["name"],
        obs_dims=int_list_key(d["obs_dims"], "obs_dims", path, 1),
        methods=_names(d["methods"], "methods", path, method_label),
        strategies=_names(d["strategies"], "strategies", path, _strategy),
        base_seed=seed_key(d["base_seed"], "base_seed", path),
        known_count=number_key(d["known_count"], "known_count", path),
        epsilon_start=number_key(d["epsilon_start"], "epsilon_start", path),
        epsilon_end=number_key(d["epsilon_end"], "epsilon_end", path),
        epsilon_decay_steps=int_key(
            d["epsilon_decay_steps"], "epsilon_decay_steps", path, 0, "an integer >= 0"
        ),
        warm_start=_bool(d["warm_start"], "warm_start", path),
        report_steps=tuple(sorted(report)),
        ties=ties_key(d["ties"], path),
        dataset=d["dataset"],
        **ints,
    )
    bad = [s for s in spec.report_steps if s > spec.steps or s % spec.checkpoint_every]
    if bad:
        raise OrlError(
            f"{path}: 'report_steps' {bad[0]} is not a checkpoint: give multiples of "
            f"checkpoint_every ({spec.checkpoint_every}) up to steps ({spec.steps})"
        )
    check_world(spec, path)
    try:
        spec.config(0, 0)  # the agent's settings, checked once
    except OrlError as exc:
        raise OrlError(f"{path}: {exc}") from None
    return spec


__all__ = ["OnlineSpec", "load_online_spec", "online_seed", "run_online_task"]
