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

import dataclasses
import functools
import hashlib
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .collect import check_collect, collector
from .datasets import Dataset, load_dataset, sample_dataset
from .errors import OrlError
from .estimators import parse_method
from .fingerprints import legacy_fingerprint, setting_content, setting_fingerprint
from .limits import check_seed
from .observations import OBS_KINDS, GaussianClasses
from .planning import check_ties
from .regions import RegionLayout
from .resources import data_path
from .worlds import DEFAULT_LAYOUT, World, load_world, random_layout

SPEC_DIR = data_path("experiments")
WORLD_DIR = DEFAULT_LAYOUT.parent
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
}


WORLD_KEYS = (
    "description",
    "layout",
    "world",
    "random_size",
    "layout_seed",
    "gamma",
    "fail_slippery",
    "fail_normal",
    "obs_kind",
    "obs_means",
    "obs_std",
)


@dataclass(frozen=True, kw_only=True)
class WorldKeys:
    """The world and observation keys of every spec, offline or online (``online_spec.py``)."""

    description: str = ""
    layout: str = "default"
    world_file: str = ""
    random_size: int | None = None
    layout_seed: int = 0
    gamma: float | None = None  # None: the world file's (layouts: 0.99, 0.8, 0.15)
    fail_slippery: float | None = None
    fail_normal: float | None = None
    obs_kind: str = "gaussian"
    obs_means: tuple[tuple[float, ...], ...] | None = None  # the paper world's two classes
    obs_std: float | None = None
    source: str = ""

    @property
    def classes(self) -> GaussianClasses | None:
        """The Gaussian observation classes set by the spec (None: the world's default)."""
        if self.obs_means is None and self.obs_std is None:
            return None
        default = GaussianClasses()
        return GaussianClasses(
            self.obs_means if self.obs_means is not None else default.means,
            self.obs_std if self.obs_std is not None else default.std,
        )

    def classes_in_effect(self, content: dict, world: World, own_data: bool = False) -> None:
        """Put the observation classes in effect into fingerprint ``content`` in place of
        obs_means / obs_std (left out for the classes every store had before the calibration,
        for terrain worlds and for a user's own data, so their fingerprints stay)."""
        content.pop("obs_means")
        content.pop("obs_std")
        classes = self.classes or GaussianClasses()
        if not (classes.is_pre_calibration or world.is_terrain_world or own_data):
            content["obs"] = {"means": classes.means, "std": classes.std}

    def world(self) -> World:
        """The world of these keys: layout or world_file (searched beside ``source``), or
        random_size with layout_seed; gamma and fail_* None mean the world's own."""
        if self.random_size is not None:
            rows = random_layout(self.random_size, self.layout_seed)
            g, fs, fn = self.gamma, self.fail_slippery, self.fail_normal
            return World(
                rows,
                0.99 if g is None else g,
                0.8 if fs is None else fs,
                0.15 if fn is None else fn,
            )
        path = _layout_path(self.world_file or self.layout, self.source)
        return load_world(path, self.gamma, self.fail_slippery, self.fail_normal)

    # --- what orl run may override; for the specs (offline, online) that have the fields
    def with_runs(self, runs: int | None):
        """The spec with another run count (``orl run --runs``; None: the spec's own)."""
        if runs is None:
            return self
        if runs < 1:
            raise OrlError(f"--runs {runs}: give at least 1 run")
        return dataclasses.replace(self, runs=runs)

    def with_ties(self, ties: str | None):
        """The spec with another tie rule for its plans (``orl run --ties``; None: the
        spec's own)."""
        if ties is None:
            return self
        return dataclasses.replace(self, ties=check_ties(ties))


@dataclass(frozen=True)
class Spec(WorldKeys):
    name: str
    obs_dims: tuple[int, ...]
    ns: tuple[int, ...]
    runs: int
    methods: tuple[str, ...]
    base_seed: int
    dataset: str = ""  # a user's dataset directory: runs are bootstrap resamples of it
    metrics: tuple[str, ...] = ("kl", "value")
    compare_with: str = ""  # a paper experiment whose published tables this one is held to
    variant: str = ""  # "obs_std=0.75" for one value of a spec file's 'vary'
    collect: str = "uniform"
    collect_epsilon: float = 0.1
    regions: str = ""  # a RegionLayout label ("block:3,none:0.2"); "" is one per state
    ties: str = "first"  # the tie rule of the planned policies (planning.TIE_RULES)

    @property
    def region_layout(self) -> RegionLayout | None:
        """The spec's region layout (None: one region per state, as always drawn)."""
        return RegionLayout.parse(self.regions) if self.regions else None

    def world(self) -> World:
        if self.dataset:
            return user_data(self.dataset)[0].world
        return super().world()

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
        return d


@functools.cache
def user_data(directory: str):
    """(dataset, truth, content hash) of a dataset directory, read once per process."""
    from .compare import resolve_truth

    ds = load_dataset(directory)
    truth, _ = resolve_truth(directory, ds.world, None)
    h = hashlib.sha256()
    for f in sorted(Path(directory).iterdir()):
        if f.is_file() and f.suffix in (".parquet", ".json"):
            h.update(f.name.encode() + b"\0" + f.read_bytes())
    return ds, truth, h.hexdigest()[:16]


def bootstrap(base: Dataset, n: int, rng: np.random.Generator) -> Dataset:
    """n transitions of ``base`` drawn with replacement (its observations and regions kept)."""
    if base.n == 0:
        raise OrlError("the dataset has no transitions to resample")
    idx = rng.integers(0, base.n, size=n)
    rewards = None if base.rewards is None else base.rewards[idx]
    return Dataset(
        base.world,
        base.states[idx],
        base.actions[idx],
        base.next_states[idx],
        base.observations,
        base.regions,
        rewards,
    )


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


def _layout_path(layout: str, source: str) -> Path:
    if layout == "default":
        return DEFAULT_LAYOUT
    for base in (Path(source).parent if source else None, WORLD_DIR, Path.cwd()):
        if base is not None:
            cand = base / layout
            for c in (cand, cand.with_suffix(".txt"), cand.with_suffix(".toml")):
                # a world named like its spec (terrains-3.toml beside terrains-3.toml) is not it
                if c.is_file() and not (source and c.resolve() == Path(source).resolve()):
                    return c
    raise OrlError(f"world {layout!r} not found (looked beside the spec, in {WORLD_DIR}, here)")


def shipped_specs() -> list[Path]:
    return sorted(SPEC_DIR.glob("*.toml"))


def resolve_spec_path(spec: str) -> Path:
    """A spec file path, or the name of a shipped spec ('paper-2d')."""
    p = Path(spec)
    if p.is_file():
        return p
    shipped = SPEC_DIR / f"{spec}.toml"
    if shipped.is_file():
        return shipped
    names = ", ".join(s.stem for s in shipped_specs())
    if p.is_dir():
        raise OrlError(
            f"experiment spec {spec!r} is a directory: give a TOML file or one of {names}"
        )
    raise OrlError(f"experiment spec {spec!r} not found: give a TOML file or one of {names}")


def is_valid_name(name) -> bool:
    """An experiment name: a letter or digit, then letters, digits, '-', '_' or '.' (it names
    a directory of the store)."""
    if not isinstance(name, str) or not name or not name[0].isalnum():
        return False
    return name.replace("-", "").replace("_", "").replace(".", "").isalnum()


def _is_int(v) -> bool:
    # bool is an int subclass: TOML 'runs = true' must not pass as 1
    return isinstance(v, int) and not isinstance(v, bool)


def _int(v, key: str, path: Path, minimum: int | None, what: str) -> int:
    if not _is_int(v) or (minimum is not None and v < minimum):
        raise OrlError(f"{path}: '{key}' must be {what}, not {v!r}")
    return v


def _seed(v, key: str, path: Path) -> int:
    return check_seed(v, f"{path}: '{key}'")


def _number(v, key: str, path: Path) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise OrlError(f"{path}: '{key}' must be a number, not {v!r}")
    return float(v)


def _means(v, path: Path):
    if v is None:
        return None
    ok = isinstance(v, list) and len(v) == 2 and all(isinstance(x, list) and x for x in v)
    if not ok or not all(_is_num(y) for x in v for y in x) or len(v[0]) != len(v[1]):
        raise OrlError(f"{path}: 'obs_means' must be two number lists, e.g. [[1, 1], [4, 4]]")
    return tuple(tuple(float(y) for y in x) for x in v)


def _is_num(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _compare_with(v, path: Path) -> str:
    if v not in ("", "paper-2d", "paper-10d"):
        raise OrlError(f"{path}: 'compare_with' must be paper-2d or paper-10d, not {v!r}")
    return v


def _regions(v, path: Path) -> str:
    """The canonical label of a 'regions' value; "" for one region per state."""
    if v == "":
        return ""
    try:
        layout = RegionLayout.parse(_str(v, "regions", path))
    except OrlError as exc:
        raise OrlError(f"{path}: 'regions': {exc}") from None
    return "" if layout.is_default else layout.label


def _ties(v, path: Path) -> str:
    try:
        return check_ties(v)
    except OrlError as exc:
        raise OrlError(f"{path}: 'ties': {exc}") from None


def _optional_number(v, key: str, path: Path) -> float | None:
    return None if v is None else _number(v, key, path)


def _str(v, key: str, path: Path) -> str:
    if not isinstance(v, str):
        raise OrlError(f"{path}: '{key}' must be a string, not {v!r}")
    return v


def _int_list(v, key: str, path: Path, minimum: int) -> tuple[int, ...]:
    if not isinstance(v, list) or not v or not all(_is_int(x) for x in v):
        raise OrlError(f"{path}: '{key}' must be a non-empty list of integers")
    if any(x < minimum for x in v):
        raise OrlError(f"{path}: every value of '{key}' must be at least {minimum}")
    if len(set(v)) != len(v):
        raise OrlError(f"{path}: '{key}' lists a value twice")
    return tuple(v)


def _dataset_keys(raw: dict, path: Path) -> dict:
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
    dim = ds.observations.shape[1]
    dims = raw.get("obs_dims", [dim])
    if dims != [dim]:
        raise OrlError(f"{path}: the dataset's observations are {dim}-D: give obs_dims = [{dim}]")
    return {**raw, "dataset": str(directory.resolve()), "obs_dims": dims}


def _read_toml(spec: str | Path) -> tuple[Path, dict]:
    path = resolve_spec_path(str(spec))
    try:
        return path, tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise OrlError(f"{path}: not valid TOML ({exc})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise OrlError(f"{path}: cannot read ({exc.__class__.__name__})") from None


CV_KEYS = {"n_folds", "folds", "cv_folds", "sigmas", "regs", "n_components_grid", "grid"}
VARY_KEYS = {"obs_std": "std", "fail_slippery": "fs", "fail_normal": "fn", "gamma": "gamma"}


def load_specs(spec: str | Path) -> list[Spec]:
    """The specs of a file: one, or one per value of its ``vary`` key (e.g. ``vary =
    {obs_std = [0.5, 1.0]}`` gives experiments NAME-std0.5 and NAME-std1, each with that value)."""
    path, raw = _read_toml(spec)
    kind = raw.pop("kind", "offline")
    if kind == "online":  # an agent learning online (orl_cli/online_spec.py)
        from .online_spec import load_online_spec

        return [load_online_spec(path, raw)]
    if kind != "offline":
        raise OrlError(f"{path}: 'kind' must be offline (the default) or online, not {kind!r}")
    if "vary" not in raw:
        return [_spec(raw, path)]
    vary = raw.pop("vary")
    if not isinstance(vary, dict) or len(vary) != 1 or next(iter(vary)) not in VARY_KEYS:
        raise OrlError(
            f"{path}: 'vary' must be one of {', '.join(VARY_KEYS)} with a list of values"
        )
    ((key, values),) = vary.items()
    if key in raw:
        raise OrlError(f"{path}: {key!r} is both set and varied: drop one")
    if not isinstance(values, list) or not values or len(set(map(repr, values))) != len(values):
        raise OrlError(f"{path}: 'vary.{key}' must be a non-empty list of distinct numbers")
    specs = []
    for v in values:
        _number(v, f"vary.{key}", path)
        name = f"{raw.get('name', '')}-{VARY_KEYS[key]}{float(v):g}"
        specs.append(_spec({**raw, key: v, "name": name, "variant": f"{key}={float(v):g}"}, path))
    return specs


def load_spec(spec: str | Path) -> Spec:
    """Read and validate a spec; every problem is a one-line OrlError naming file and key."""
    specs = load_specs(spec)
    if len(specs) > 1:
        raise OrlError(f"{specs[0].source}: a spec with variants: use load_specs")
    return specs[0]


def _spec(raw: dict, path: Path) -> Spec:
    unknown = sorted(set(raw) - set(REQUIRED) - set(OPTIONAL))
    if unknown and set(unknown) & CV_KEYS:
        raise OrlError(
            f"{path}: unknown key(s) {', '.join(unknown)}: CV folds and grids are set in the "
            'method\'s label, e.g. methods = ["Comp(CV, folds=3, M=1..4, reg=[0.01, 1])", '
            '"Sim(CV, sigma=[1, 2, 4])"]'
        )
    if unknown:
        valid = ", ".join((*REQUIRED, *OPTIONAL))
        raise OrlError(f"{path}: unknown key(s) {', '.join(unknown)}; valid keys: {valid}")
    if "dataset" in raw:
        raw = _dataset_keys(raw, path)
    missing = [k for k in REQUIRED if k not in raw]
    if missing:
        raise OrlError(f"{path}: missing key(s) {', '.join(missing)}")
    d = {**OPTIONAL, **raw}
    if not is_valid_name(d["name"]):
        raise OrlError(f"{path}: 'name' must be letters, digits, '-', '_' or '.'")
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
        obs_dims=_int_list(d["obs_dims"], "obs_dims", path, 1),
        ns=_int_list(d["ns"], "ns", path, 1),
        runs=_int(d["runs"], "runs", path, 1, "a positive integer"),
        methods=tuple(labels),
        base_seed=_seed(d["base_seed"], "base_seed", path),
        dataset=d["dataset"],
        compare_with=_compare_with(d["compare_with"], path),
        variant=d["variant"],
        metrics=tuple(metrics),
        collect=_str(d["collect"], "collect", path),
        collect_epsilon=_number(d["collect_epsilon"], "collect_epsilon", path),
        regions=_regions(d["regions"], path),
        ties=_ties(d["ties"], path),
    )
    try:
        check_collect(spec.collect, spec.collect_epsilon)
    except OrlError as exc:
        raise OrlError(f"{path}: 'collect': {exc}") from None
    return check_world(spec, path)


def world_keys(d: dict, raw: dict, path: Path) -> dict:
    """The ``WorldKeys`` fields of a spec's keys (``d``: with their defaults), checked."""
    if d["obs_kind"] not in OBS_KINDS:
        raise OrlError(f"{path}: 'obs_kind' must be one of {', '.join(OBS_KINDS)}")
    if "world" in raw and ("layout" in raw or "random_size" in raw):
        raise OrlError(f"{path}: give one of 'world', 'layout' or 'random_size'")
    random_size = d["random_size"]
    if random_size is not None:  # TOML has no null: absent means the layout file
        random_size = _int(random_size, "random_size", path, None, "an integer")
    return dict(
        description=_str(d["description"], "description", path),
        layout=_str(d["layout"], "layout", path),
        world_file=_str(d["world"], "world", path),
        random_size=random_size,
        layout_seed=_seed(d["layout_seed"], "layout_seed", path),
        gamma=_optional_number(d["gamma"], "gamma", path),
        fail_slippery=_optional_number(d["fail_slippery"], "fail_slippery", path),
        fail_normal=_optional_number(d["fail_normal"], "fail_normal", path),
        obs_kind=d["obs_kind"],
        obs_means=_means(d["obs_means"], path),
        obs_std=_optional_number(d["obs_std"], "obs_std", path),
        source=str(path),
    )


def check_world(spec, path: Path):
    """``spec`` once its world and observation classes are known to build; else OrlError."""
    try:
        spec.world()
        spec.classes  # noqa: B018  (validates means and std)
    except OrlError as exc:
        raise OrlError(f"{path}: world: {exc}") from None
    if spec.classes is not None and spec.world().is_terrain_world:
        raise OrlError(
            f"{path}: obs_means/obs_std are for the paper's layouts; a terrain world "
            "sets its observations in its file"
        )
    return spec
