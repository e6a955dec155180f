"""Experiment specs (TOML in ``data/experiments/``) and their tasks.

A spec names the world, the observation kind and dimensions, the sample sizes N, the number of
runs, the methods, the metrics and a base seed. One *task* is (experiment, obs_dim, N, run): one
dataset shared by every method (so that methods can be compared paired over runs). Seeds come
from ``SeedSequence([base_seed, N, run])``, never from the order of execution; the observation
dimension is left out on purpose, so a 10-D run shares its transitions and its two informative
observation dimensions with the 2-D run of the same seed (as the paper's Tables 3-4 reuse the
Comp(1) and Single task figures of Tables 1-2).
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from orl_cli.datasets.collect import check_collect, collector
from orl_cli.datasets.dataset import sample_dataset
from orl_cli.errors import OrlError
from orl_cli.estimators import parse_method
from orl_cli.planning.rewards import check_rewards
from orl_cli.version import __version__
from orl_cli.world.regions import RegionLayout

from .fingerprints import legacy_fingerprint, setting_content, setting_fingerprint
from .keys import (
    WorldKeys,
    check_world,
    int_key,
    int_list_key,
    number_key,
    preamble,
    seed_key,
    str_key,
    ties_key,
    world_keys,
)
from .userdata import bootstrap, user_data

METRICS = ("kl", "value")
REQUIRED = ("name", "obs_dims", "ns", "runs", "methods", "base_seed")
OPTIONAL = {
    "description": "",
    "dataset": "",
    "layout": "default",
    "world": "",
    "random_size": None,
    "layout_seed": 0,
    "gamma": None,
    "fail_slippery": None,
    "fail_normal": None,
    "obs_kind": "gaussian",
    "metrics": ["kl", "value"],
    "obs_means": None,
    "obs_std": None,
    "compare_with": "",
    "variant": "",
    "collect": "uniform",
    "collect_epsilon": 0.1,
    "regions": "",
    "ties": "first",
    "rewards": "world",
}


@dataclass(frozen=True)
class Spec(WorldKeys):
    name: str
    obs_dims: tuple[int, ...]
    ns: tuple[int, ...]
    runs: int
    methods: tuple[str, ...]
    base_seed: int
    metrics: tuple[str, ...] = ("kl", "value")
    compare_with: str = ""  # a paper experiment whose published tables this one is held to
    variant: str = ""  # "obs_std=0.75" for one value of a spec file's 'vary'
    collect: str = "uniform"
    collect_epsilon: float = 0.1
    regions: str = ""  # a RegionLayout label ("block:3,none:0.2"); "" is one per state
    ties: str = "first"  # the tie rule of the planned policies (planning.TIE_RULES)
    rewards: str = "world"  # plan with the world's rewards, or "data": a dataset's reward column

    @property
    def region_layout(self) -> RegionLayout | None:
        """The spec's region layout (None: one region per state, as always drawn)."""
        return RegionLayout.parse(self.regions) if self.regions else None

    def task_data(self, obs_dim: int, n: int, run: int):
        """The task's dataset and the true model it is judged against: a fresh draw from
        the world, or (``dataset`` specs) a bootstrap resample of size n of the user's
        transitions with the dataset's own truth (truth.parquet, else its world's dynamics)."""
        ss = task_seed(self, n, run)
        if self.dataset:
            base, truth, _ = user_data(self.dataset)
            return bootstrap(base, n, np.random.default_rng(ss)), truth
        world = self.world()
        gather = collector(self.collect, self.collect_epsilon)
        ds = sample_dataset(
            world, n, ss, obs_dim=obs_dim, obs_kind=self.obs_kind, classes=self.classes,
            transitions=gather, regions=self.region_layout,
        )  # fmt: skip
        return ds, world.true_outcome_probs

    def tasks(self, runs: int | None = None) -> list[tuple[int, int, int]]:
        """Task keys (obs_dim, N, run), in a fixed order."""
        r = self.runs if runs is None else runs
        return [(d, n, k) for d in self.obs_dims for n in self.ns for k in range(r)]

    def tie_seed(self, n: int, run: int) -> int | None:
        """The seed of a task's random tie-break (None with ``ties = "first"``)."""
        return tie_seed(self, n, run) if self.ties == "random" else None

    grows = True  # rows are per (task, method): the spec may gain methods (growth.py)

    @functools.cached_property
    def setting(self) -> dict:
        """What decides a row's numbers but its method (``fingerprints.setting_content``)."""
        return setting_content(self)

    def __getstate__(self) -> dict:
        """A pickled spec (sent to a worker) leaves its cached ``setting`` behind: the worker
        computes its own from the files it reads, so rows computed with other world or data
        files carry another fingerprint and are refused before they are stored."""
        state = dict(self.__dict__)
        state.pop("setting", None)
        return state

    @property
    def fingerprint(self) -> str:
        """The setting fingerprint: of everything that decides a row's numbers but its
        method; not which tasks or methods there are (``fingerprints.py``)."""
        return setting_fingerprint(self.setting)

    def legacy_fingerprint(self, methods=None) -> str:
        """The fingerprint of stores written before methods could grow (manifest schema 1):
        the setting with ``methods`` (default: the spec's), in their order."""
        return legacy_fingerprint(self.setting, self.methods if methods is None else methods)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["version"] = __version__
        d["observation_classes"] = self.classes_record()
        return d


def task_seed(spec: Spec, n: int, run: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([int(spec.base_seed), int(n), int(run)])


def method_seed(spec: Spec, n: int, run: int) -> int:
    """The integer seed of EM restarts and CV folds of a task (shared by all its methods)."""
    return int(task_seed(spec, n, run).generate_state(1)[0])


TIE_STREAM = 0x7469  # 'ti': the tie-break's entropy word, apart from the data's spawned streams


def tie_seed(spec: Spec, n: int, run: int) -> int:
    """The integer seed of a task's random tie-break, from the run's seeds: one for every
    method of the task (tied states are broken alike, paired as the data are), whatever the
    order of the methods, and independent of the data's and the methods' streams."""
    ss = np.random.SeedSequence([int(spec.base_seed), int(n), int(run), TIE_STREAM])
    return int(ss.generate_state(1)[0])


def _compare_with(v, path: Path) -> str:
    if v not in ("", "paper-2d", "paper-10d"):
        raise OrlError(f"{path}: 'compare_with' must be paper-2d or paper-10d, not {v!r}")
    return v


def _regions(v, path: Path) -> str:
    """The canonical label of a 'regions' value; "" for one region per state."""
    if v == "":
        return ""
    try:
        layout = RegionLayout.parse(str_key(v, "regions", path))
    except OrlError as exc:
        raise OrlError(f"{path}: 'regions': {exc}") from None
    return "" if layout.is_default else layout.label


def dataset_keys(raw: dict, path: Path) -> dict:
    """A spec on a user's dataset: the directory resolved (beside the spec, else as given),
    its world and observation dimension taken from it."""
    d = raw["dataset"]
    if not isinstance(d, str) or not d:
        raise OrlError(f"{path}: 'dataset' must be the path of a dataset directory")
    own = ("world", "layout", "random_size", "obs_kind", "collect", "regions")
    clash = [k for k in own if k in raw]
    if clash:
        raise OrlError(
            f"{path}: 'dataset' brings its own world, observations and regions: drop {clash[0]!r}"
        )
    beside = path.parent / d
    directory = beside if beside.is_dir() else Path(d)
    try:
        ds = user_data(str(directory.resolve()))[0]
    except OrlError as exc:
        raise OrlError(f"{path}: dataset: {exc}") from None
    if ds.n == 0:
        raise OrlError(
            f"{path}: dataset {d}: it has no transitions to resample; give one with data"
        )
    dim = ds.observations.shape[1]
    dims = raw.get("obs_dims", [dim])
    if dims != [dim]:
        raise OrlError(f"{path}: the dataset's observations are {dim}-D: give obs_dims = [{dim}]")
    return {**raw, "dataset": str(directory.resolve()), "obs_dims": dims}


def rewards_key(v, path: Path) -> str:
    try:
        return check_rewards(v)
    except OrlError as exc:
        raise OrlError(f"{path}: 'rewards': {exc}") from None


def _cv_hint(unknown, path: Path) -> None:
    if set(unknown) & CV_KEYS:
        raise OrlError(
            f"{path}: unknown key(s) {', '.join(unknown)}: CV folds and grids are set in the "
            'method\'s label, e.g. methods = ["Comp(CV, folds=3, M=1..4, reg=[0.01, 1])", '
            '"Sim(CV, sigma=[1, 2, 4])"]'
        )


CV_KEYS = {"n_folds", "folds", "cv_folds", "sigmas", "regs", "n_components_grid", "grid"}


def build_spec(raw: dict, path: Path) -> Spec:
    """An offline spec from its parsed TOML (``kind`` and ``vary`` already removed)."""
    fill = (lambda r: dataset_keys(r, path)) if "dataset" in raw else None
    d = preamble(
        raw, path, REQUIRED, OPTIONAL, hint=lambda unknown: _cv_hint(unknown, path), fill=fill
    )
    if not isinstance(d["methods"], list) or not d["methods"]:
        raise OrlError(f"{path}: 'methods' must be a non-empty list of method names")
    for m in d["methods"]:
        try:
            parse_method(m)
        except OrlError as exc:
            raise OrlError(f"{path}: 'methods': {exc}") from None
    labels = [parse_method(m).label for m in d["methods"]]
    if len(set(labels)) != len(labels):
        raise OrlError(f"{path}: 'methods' names the same method twice")
    keys = world_keys(d, raw, path)
    metrics = d["metrics"]
    if not isinstance(metrics, list) or not metrics or any(m not in METRICS for m in metrics):
        raise OrlError(f"{path}: 'metrics' must be a non-empty list from {', '.join(METRICS)}")
    spec = Spec(
        **keys,
        name=d["name"],
        obs_dims=int_list_key(d["obs_dims"], "obs_dims", path, 1),
        ns=int_list_key(d["ns"], "ns", path, 1),
        runs=int_key(d["runs"], "runs", path, 1, "a positive integer"),
        methods=tuple(labels),
        base_seed=seed_key(d["base_seed"], "base_seed", path),
        dataset=d["dataset"],
        compare_with=_compare_with(d["compare_with"], path),
        variant=d["variant"],
        metrics=tuple(metrics),
        collect=str_key(d["collect"], "collect", path),
        collect_epsilon=number_key(d["collect_epsilon"], "collect_epsilon", path),
        regions=_regions(d["regions"], path),
        ties=ties_key(d["ties"], path),
        rewards=rewards_key(d["rewards"], path),
    )
    try:
        check_collect(spec.collect, spec.collect_epsilon)
    except OrlError as exc:
        raise OrlError(f"{path}: 'collect': {exc}") from None
    _check_folds(spec, path)
    return check_world(spec, path)


def _check_folds(spec: Spec, path: Path) -> None:
    """A CV method needs at least as many transitions as folds in every task: refused with
    the spec, not in the first task (once the store names the spec)."""
    n = min(spec.ns)
    for label in spec.methods:
        method = parse_method(label)
        defaults = method.cls().get_params()
        if "n_folds" not in defaults:
            continue
        folds = int(method.params.get("n_folds", defaults["n_folds"]))
        if n < folds:
            raise OrlError(
                f"{path}: {label} cross-validates over {folds} folds, more than the {n} "
                f"transitions of ns = {n}: give fewer folds or larger ns"
            )
