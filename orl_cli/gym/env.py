"""Any orl world as a Gymnasium environment: ``GridEnv``, registered as ``orl/Grid-v0``.

- Observations: ``Discrete(world.n_states)``, the state id of the *full* grid (row-major
  ``r * width + c``, terminal cells included), i.e. the ids of orl's files, so a transition
  ``(obs, action, next obs)`` can be written to ``transitions.parquet`` as it is.
- Actions: ``Discrete(4)``, 0 up, 1 down, 2 left, 3 right.
- Dynamics: the world's true model (``true_outcome_probs``, ``outcome_next_state``,
  ``outcome_rewards``, ``outcome_terminal``); an episode starts at S (or at
  ``options={"state": id}``, any learnable state) and terminates on entering a terminal cell.
- ``info``: ``region`` and ``observation``, the observation vector phi(u) of the region of the
  current state (one region per learnable state, as ``orl data`` makes them; ``-1`` / ``None``
  on terminal cells), ``outcome``, the index (0..8) of the step's displacement outcome (-1 after
  a reset; with bounces and teleports several outcomes can lead to one next state), and
  ``prob``, its probability. The vectors are
  drawn once per env seed, exactly those of ``sample_dataset(world, n, seed)`` (and
  ``orl data --seed``), so an agent's observations match an orl dataset of the same seed.
- ``max_episode_steps``: truncate after that many steps (``gymnasium.make`` takes the same
  argument itself and wraps the env in ``TimeLimit``; ``orl/Grid-v0`` is registered with
  ``MAX_EPISODE_STEPS``, 1000, as Gymnasium registers FrozenLake with its own limit).
- Rendering: ``"ansi"`` (the layout, the agent's cell in brackets) and ``"rgb_array"``.

Gymnasium is an optional extra (``pip install 'orl[gym]'``). Gymnasium 1.x has no plugin entry
points any more (0.x read ``gymnasium.envs``), so the id is registered when this module is
imported: ``import orl_cli.gym.env`` then ``gymnasium.make("orl/Grid-v0", world=...)``, or in one
step ``gymnasium.make("orl_cli.gym.env:orl/Grid-v0", world=...)``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orl_cli.errors import OrlError

try:
    import gymnasium
    from gymnasium import spaces
except ImportError:  # a one-line error naming the fix, not a traceback into gymnasium
    raise OrlError("orl_cli.gym.env needs Gymnasium: pip install 'orl[gym]'") from None

from orl_cli.datasets.dataset import sample_dataset  # noqa: E402
from orl_cli.world.environment import MAX_EPISODE_STEPS  # noqa: E402
from orl_cli.world.files import load_world  # noqa: E402
from orl_cli.world.worlds import World

ENV_ID = "orl/Grid-v0"
CELL_PIXELS = 16
# cell colours of rgb_array by layout character; other characters (terrain worlds) get a
# palette colour of their own, fixed by the sorted characters of the world
CHAR_COLOURS = {
    "#": (90, 90, 90),
    ".": (255, 255, 255),
    "~": (127, 184, 230),
    "S": (144, 238, 144),
    "G": (255, 215, 0),
}
PALETTE = ((214, 158, 110), (152, 223, 138), (197, 176, 213), (247, 182, 210), (188, 189, 34))
AGENT_COLOUR = (220, 20, 60)


def as_world(world: World | str | Path | None) -> World:
    """A World from a World, None (the paper's default), a world file (layout, world TOML or
    ``world.json``) or a dataset directory (its ``world.json``)."""
    if world is None or hasattr(world, "true_outcome_probs"):  # a grid or a tabular world
        return load_world() if world is None else world
    if isinstance(world, str | Path):
        path = Path(world)
        return load_world(path / "world.json" if path.is_dir() else path)
    raise OrlError(f"world must be a World or a path, not {type(world).__name__}")


class GridEnv(gymnasium.Env):
    """An orl world as a Gymnasium environment (see the module docstring).

    Parameters
    ----------
    world : World, str, Path or None
        The world (None: the paper's default world).
    obs_dim : int
        Dimension of the regions' observation vectors in ``info``.
    obs_kind : str
        ``gaussian`` or ``discrete`` observation vectors.
    max_episode_steps : int, optional
        Truncate an episode after this many steps.
    render_mode : str, optional
        ``"ansi"`` or ``"rgb_array"``.
    model : ndarray or str or Path, optional
        Dynamics other than the world's: (n_learnable, A, K) outcome probabilities, or a model
        file of ``orl fit``, so that any agent can be trained on an estimated model (rewards
        and ends stay the world's).
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(
        self,
        world: World | str | Path | None = None,
        obs_dim: int = 2,
        obs_kind: str = "gaussian",
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        model=None,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise OrlError(f"render_mode {render_mode!r}: use 'ansi', 'rgb_array' or None")
        if max_episode_steps is not None and max_episode_steps < 1:
            raise OrlError(f"max_episode_steps = {max_episode_steps} must be at least 1")
        self.world = as_world(world)
        sample_dataset(self.world, 0, 0, obs_dim=obs_dim, obs_kind=obs_kind)  # check them now
        self.obs_dim, self.obs_kind = obs_dim, obs_kind
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        self.observation_space = spaces.Discrete(self.world.n_states)
        self.action_space = spaces.Discrete(self.world.n_actions)
        self.probs = self._model(model)
        cum = np.cumsum(self.probs, axis=2)
        # normalised by the last entry: trailing zero-probability outcomes sit at exactly 1.0,
        # so a uniform draw in [0, 1) never selects them
        self._cum = cum / cum[..., -1:]
        self._phi: np.ndarray | None = None
        self._region = np.full(self.world.n_learnable, -1)
        self._phi_seed: int | None = None
        self.state: int | None = None
        self.steps = 0
        self._over = False

    # --- the Gymnasium API --------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self._phi is None or self._phi_seed != self.np_random_seed:
            self._draw_observations()
        start = (options or {}).get("state", self.world.start)
        if (
            not isinstance(start, int | np.integer)
            or not 0 <= start < self.world.n_states
            or self.world.learnable_index[start] < 0
        ):
            raise OrlError(f"options['state'] = {start!r} is not a learnable (non-terminal) state")
        self.state, self.steps, self._over = int(start), 0, False
        return self.state, self._info(prob=1.0, outcome=-1)

    def step(self, action):
        if self.state is None:
            raise OrlError("call reset() before step()")
        if self._over:
            raise OrlError("the episode has ended: call reset() before step()")
        if not self.action_space.contains(action):
            names = ", ".join(self.world.action_names)
            raise OrlError(
                f"action {action!r} is not one of 0..{self.world.n_actions - 1} ({names})"
            )
        w, a = self.world, int(action)
        li = w.learnable_index[self.state]
        o = int(np.searchsorted(self._cum[li, a], self.np_random.random(), side="right"))
        self.state = int(w.outcome_next_state[li, o])
        self.steps += 1
        terminated = bool(w.outcome_terminal[li, o])
        limit = self.max_episode_steps
        truncated = not terminated and limit is not None and self.steps >= limit
        self._over = terminated or truncated
        info = self._info(prob=float(self.probs[li, a, o]), outcome=o)
        return self.state, float(w.outcome_rewards[li, a, o]), terminated, truncated, info

    def _model(self, model) -> np.ndarray:
        """The dynamics: the world's, an array of its shape, or a model file's."""
        w = self.world
        if model is None:
            return w.true_outcome_probs
        if isinstance(model, str | Path):
            from orl_cli.datasets.modelfile import read_model

            return read_model(Path(model), w)[0]
        probs = np.asarray(model, dtype=float)
        shape = (w.n_learnable, w.n_actions, w.n_outcomes)
        if probs.shape != shape or not np.isfinite(probs).all() or (probs < 0).any():
            raise OrlError(
                f"model must be finite probabilities of shape {shape}, not {probs.shape}"
            )
        if not np.allclose(probs.sum(axis=2), 1.0, atol=1e-9):
            raise OrlError("model: every (state, action) row must sum to 1")
        return w.merge_outcomes(probs)

    def render(self):
        if self.render_mode == "ansi":
            return self.render_text()
        if self.render_mode == "rgb_array":
            return self.render_rgb()
        return None

    # --- observations and rendering -----------------------------------------------------------
    def _draw_observations(self) -> None:
        """phi(u) of every region, drawn once per env seed like ``sample_dataset``'s."""
        seed = self.np_random_seed
        if seed < 0:  # np_random was set by hand: no seed to share with orl's datasets
            seed = int(self.np_random.integers(2**63))
        ds = sample_dataset(self.world, 0, seed, obs_dim=self.obs_dim, obs_kind=self.obs_kind)
        self._phi, self._region = ds.observations, ds.regions.region[:, 0]
        self._phi_seed = self.np_random_seed

    @property
    def observations(self) -> np.ndarray:
        """(n_regions, obs_dim) observation vectors of the current env seed (after reset)."""
        if self._phi is None:
            raise OrlError("call reset() first: the observations are drawn per env seed")
        return self._phi.copy()

    def _info(self, prob: float, outcome: int) -> dict:
        li = self.world.learnable_index[self.state]
        region = int(self._region[li]) if li >= 0 else -1
        phi = self._phi[region].copy() if region >= 0 else None  # a new array every call
        return {"region": region, "observation": phi, "outcome": outcome, "prob": prob}

    def render_text(self) -> str:
        """The layout, one character per cell, the agent's cell in brackets."""
        w = self.world
        lines = []
        for r in range(w.height):
            cells = w.cells[r * w.width : (r + 1) * w.width]
            lines.append(
                "".join(
                    f"[{ch}]" if r * w.width + c == self.state else f" {ch} "
                    for c, ch in enumerate(cells)
                )
            )
        return "\n".join(lines) + "\n"

    def render_rgb(self) -> np.ndarray:
        """(height * 16, width * 16, 3) uint8 image: cells by character, the agent a square."""
        w, k = self.world, CELL_PIXELS
        others = sorted(set(w.cells.tolist()) - set(CHAR_COLOURS))
        colours = {**CHAR_COLOURS, **{ch: PALETTE[i % len(PALETTE)] for i, ch in enumerate(others)}}
        cells = np.array([colours[ch] for ch in w.cells], dtype=np.uint8)
        image = cells.reshape(w.height, w.width, 3).repeat(k, axis=0).repeat(k, axis=1)
        image[::k, :] = image[:, ::k] = 176  # grid lines
        if self.state is not None:
            r, c = divmod(self.state, w.width)  # drawing position only
            image[r * k + 4 : (r + 1) * k - 3, c * k + 4 : (c + 1) * k - 3] = AGENT_COLOUR
        return image


def register_envs() -> None:
    """Register ``orl/Grid-v0`` (once) with Gymnasium's registry."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID, entry_point="orl_cli.gym.env:GridEnv", max_episode_steps=MAX_EPISODE_STEPS
        )


register_envs()

__all__ = ["ENV_ID", "GridEnv", "as_world", "register_envs"]
