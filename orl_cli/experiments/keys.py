"""What every spec file shares, offline or online: the file read once, its keys checked in one
preamble (unknown keys, missing keys, defaults, the name rule), the world and observation keys
(``WorldKeys``), and the parsers of key values that give every spec the same one-line errors.
"""

from __future__ import annotations

import dataclasses
import stat
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

from orl_cli.errors import OrlError
from orl_cli.planning.solve import check_ties
from orl_cli.utils.kept import kept
from orl_cli.utils.limits import check_seed, is_int
from orl_cli.utils.plaintext import check_name_bytes, is_valid_name
from orl_cli.utils.resources import data_path
from orl_cli.utils.textfiles import loads_toml
from orl_cli.world.files import DEFAULT_LAYOUT, load_world
from orl_cli.world.layouts import random_layout
from orl_cli.world.observations import OBS_KINDS, GaussianClasses
from orl_cli.world.worlds import World

SPEC_DIR = data_path("experiments")


WORLD_DIR = DEFAULT_LAYOUT.parent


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
    """The world and observation keys of every spec, offline or online (``online.py``)."""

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
    dataset: str = ""  # a user's dataset directory: its world, observations and regions (offline
    # runs are bootstrap resamples of its transitions, online agents see its observations)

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

    def classes_record(self) -> dict | None:
        """The Gaussian classes this spec's observations are drawn from, for the manifest (the
        report states them, ``report/fitted.py``): means, std and whether the std is the
        fitted default; None where no classes apply (a user's data, a terrain world, discrete
        observations)."""
        if self.dataset or self.obs_kind != "gaussian" or self.world().is_terrain_world:
            return None
        c = self.classes or GaussianClasses()
        return {
            "means": [list(m) for m in c.means],
            "std": c.std,
            "default_std": self.obs_std is None,
        }

    def world(self) -> World:
        """The world of these keys: layout or world_file (searched beside ``source``), or
        random_size with layout_seed; gamma and fail_* None mean the world's own; a
        ``dataset`` spec's world is the dataset's.

        Kept per process by what decides it (``_kept_world``): a sweep's tasks, its
        fingerprint and its checks share one world and the tables it derives once."""
        if self.dataset:
            from .userdata import user_data

            return user_data(self.dataset)[0].world
        numbers = (self.gamma, self.fail_slippery, self.fail_normal)
        if self.random_size is not None:
            key = ("random", self.random_size, self.layout_seed, *map(repr, numbers))
            return _kept_world(key, self._random_world)
        path = layout_path(self.world_file or self.layout, self.source)
        content = _small_file_bytes(path)
        if content is None:  # not a small regular file: load_world gives its error
            return load_world(path, *numbers)
        key = ("file", str(path), content, *map(repr, numbers))
        return _kept_world(key, lambda: load_world(path, *numbers))

    def _random_world(self) -> World:
        rows = random_layout(self.random_size, self.layout_seed)
        g, fs, fn = self.gamma, self.fail_slippery, self.fail_normal
        return World(
            rows,
            0.99 if g is None else g,
            0.8 if fs is None else fs,
            0.15 if fn is None else fn,
        )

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


WORLDS_KEPT = 8  # worlds of the specs a process runs (orl run: one or a few)
WORLD_FILE_KEPT_BYTES = 1 << 22  # world files up to 4 MiB are kept by their bytes
_worlds: OrderedDict = OrderedDict()


def _kept_world(key: tuple, build) -> World:
    """The world of ``key``, built once per process (the last WORLDS_KEPT kept): a world
    file's key holds its path and bytes, so an edited file is read again. A world is
    immutable (a frozen dataclass whose tables are derived on first use), so sharing it
    changes no number; a sweep task no longer reads and checks its world three times, and
    every task reuses its derived tables (outcomes, true model, fingerprint)."""
    return kept(_worlds, key, build, WORLDS_KEPT)


def _small_file_bytes(path: Path) -> bytes | None:
    """The bytes of a regular file up to WORLD_FILE_KEPT_BYTES, else None (nothing is read
    from a FIFO or a device, nor a large file before ``load_world`` checks its size)."""
    try:
        st = path.stat()
        if not stat.S_ISREG(st.st_mode) or st.st_size > WORLD_FILE_KEPT_BYTES:
            return None
        return path.read_bytes()
    except OSError:
        return None


def layout_path(layout: str, source: str) -> Path:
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


def int_key(v, key: str, path: Path, minimum: int | None, what: str) -> int:
    if not is_int(v) or (minimum is not None and v < minimum):
        raise OrlError(f"{path}: '{key}' must be {what}, not {v!r}")
    return v


def seed_key(v, key: str, path: Path) -> int:
    return check_seed(v, f"{path}: '{key}'")


def number_key(v, key: str, path: Path) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise OrlError(f"{path}: '{key}' must be a number, not {v!r}")
    return float(v)


def means_key(v, path: Path):
    if v is None:
        return None
    ok = isinstance(v, list) and len(v) == 2 and all(isinstance(x, list) and x for x in v)
    if not ok or not all(is_number(y) for x in v for y in x) or len(v[0]) != len(v[1]):
        raise OrlError(f"{path}: 'obs_means' must be two number lists, e.g. [[1, 1], [4, 4]]")
    return tuple(tuple(float(y) for y in x) for x in v)


def is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def ties_key(v, path: Path) -> str:
    try:
        return check_ties(v)
    except OrlError as exc:
        raise OrlError(f"{path}: 'ties': {exc}") from None


def optional_number_key(v, key: str, path: Path) -> float | None:
    return None if v is None else number_key(v, key, path)


def str_key(v, key: str, path: Path) -> str:
    if not isinstance(v, str):
        raise OrlError(f"{path}: '{key}' must be a string, not {v!r}")
    return v


def int_list_key(v, key: str, path: Path, minimum: int) -> tuple[int, ...]:
    if not isinstance(v, list) or not v or not all(is_int(x) for x in v):
        raise OrlError(f"{path}: '{key}' must be a non-empty list of integers")
    if any(x < minimum for x in v):
        raise OrlError(f"{path}: every value of '{key}' must be at least {minimum}")
    if len(set(v)) != len(v):
        raise OrlError(f"{path}: '{key}' lists a value twice")
    return tuple(v)


def read_toml(spec: str | Path) -> tuple[Path, dict]:
    path = resolve_spec_path(str(spec))
    if path.exists() and not path.is_file():  # a FIFO's read would block for ever
        raise OrlError(f"{path}: not a regular file (a FIFO, socket or device): give a file")
    try:
        return path, loads_toml(path.read_text(), path)
    except (OSError, UnicodeDecodeError) as exc:
        raise OrlError(f"{path}: cannot read ({exc.__class__.__name__})") from None


def world_keys(d: dict, raw: dict, path: Path) -> dict:
    """The ``WorldKeys`` fields of a spec's keys (``d``: with their defaults), checked."""
    if d["obs_kind"] not in OBS_KINDS:
        raise OrlError(f"{path}: 'obs_kind' must be one of {', '.join(OBS_KINDS)}")
    if "world" in raw and ("layout" in raw or "random_size" in raw):
        raise OrlError(f"{path}: give one of 'world', 'layout' or 'random_size'")
    random_size = d["random_size"]
    if random_size is not None:  # TOML has no null: absent means the layout file
        random_size = int_key(random_size, "random_size", path, None, "an integer")
    return dict(
        description=str_key(d["description"], "description", path),
        layout=str_key(d["layout"], "layout", path),
        world_file=str_key(d["world"], "world", path),
        random_size=random_size,
        layout_seed=seed_key(d["layout_seed"], "layout_seed", path),
        gamma=optional_number_key(d["gamma"], "gamma", path),
        fail_slippery=optional_number_key(d["fail_slippery"], "fail_slippery", path),
        fail_normal=optional_number_key(d["fail_normal"], "fail_normal", path),
        obs_kind=d["obs_kind"],
        obs_means=means_key(d["obs_means"], path),
        obs_std=optional_number_key(d["obs_std"], "obs_std", path),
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


def preamble(raw: dict, path: Path, required, optional: dict, hint=None, fill=None) -> dict:
    """The keys of a spec file checked as every kind checks them: unknown keys (``hint(unknown)``
    may raise a more helpful error first), ``fill(raw)`` (keys a dataset brings), missing keys,
    the defaults, and the name rule. Returns the keys with their defaults."""
    unknown = sorted(set(raw) - set(required) - set(optional))
    if unknown and hint is not None:
        hint(unknown)
    if unknown:
        valid = ", ".join(("kind", *required, *optional))
        raise OrlError(f"{path}: unknown key(s) {', '.join(unknown)}; valid keys: {valid}")
    if fill is not None:
        raw = fill(raw)
    missing = [k for k in required if k not in raw]
    if missing:
        raise OrlError(f"{path}: missing key(s) {', '.join(missing)}")
    d = {**optional, **raw}
    if not is_valid_name(d["name"]):
        raise OrlError(f"{path}: 'name' must be letters, digits, '-', '_' or '.'")
    check_name_bytes(d["name"], f"{path}: 'name'")
    return d
