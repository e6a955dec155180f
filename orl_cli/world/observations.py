"""Observation vectors phi(u) of observed regions (paper sections 3 and 5.1, DESIGN.md).

Gaussian: slippery and non-slippery regions draw their first two dimensions from two
Gaussians (means (4, 4) and (1, 1), std 0.75 by default, chosen by the held-out calibration:
the paper gives no parameters, only "quite separated" and its Figure 2); every further
dimension is N(0, 1) noise for all regions (the 10-D case of section 5.2).
Discrete: integer-coded features for Naive Bayes gating (eq. 6); the first two are informative
(levels 0..2, skewed towards 2 on slippery regions), the rest uniform noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.utils.limits import check_magnitude

GAUSS_MEANS = np.array([[1.0, 1.0], [4.0, 4.0]])  # row = class (0 normal, 1 slippery)
# The std of the classes, chosen on held-out seeds (calibrate-heldout-a/-b, base seeds 1 and 2,
# disjoint from the reporting seed; docs/paper.md "Settings fitted to the paper"): the lowest
# pooled mean |diff| from Table 1, the criterion written into the specs before the run. It was
# 1.0 from a fit on the reporting seed itself (issue 14), and 0.5 before any fit.
GAUSS_STD = 0.75
PRE_CALIBRATION_STD = 0.5  # the default before the calibration (stores written then: 0.5)
DISCRETE_PROBS = np.array([[0.7, 0.2, 0.1], [0.1, 0.2, 0.7]])
OBS_KINDS = ("gaussian", "discrete")


@dataclass(frozen=True)
class GaussianClasses:
    """The paper world's two Gaussian observation classes: their means and a common std
    (the paper gives neither: "quite separated", its Figure 2)."""

    means: tuple[tuple[float, ...], tuple[float, ...]] = ((1.0, 1.0), (4.0, 4.0))
    std: float = GAUSS_STD

    def __post_init__(self):
        m = np.asarray(self.means, dtype=float)
        if m.ndim != 2 or m.shape[0] != 2 or m.shape[1] < 1 or not np.isfinite(m).all():
            raise OrlError(
                "observation means must be two finite vectors of one length (normal, slippery),"
                " e.g. 1,1:4,4"
            )
        if not (np.isfinite(self.std) and self.std > 0):
            raise OrlError(f"observation std {self.std!r} must be a positive number")
        for x in (*m.ravel().tolist(), self.std):
            check_magnitude(x, "observation mean or std", "scale the observations down")

    @property
    def is_pre_calibration(self) -> bool:
        """The classes every store was written with before the calibration (std 0.5): their
        specs' fingerprints leave the classes out, and keep doing so for these values."""
        return self == GaussianClasses(std=PRE_CALIBRATION_STD)


def parse_means(text: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """'1,1:4,4' -> ((1, 1), (4, 4)): the normal class's mean, then the slippery one's."""
    parts = text.split(":")
    try:
        vecs = tuple(tuple(float(x) for x in p.split(",")) for p in parts)
    except ValueError:
        raise OrlError(f"observation means {text!r}: give two vectors, e.g. 1,1:4,4") from None
    if len(vecs) != 2:
        raise OrlError(f"observation means {text!r}: give two vectors, e.g. 1,1:4,4")
    return vecs


def sample_observations(
    classes: np.ndarray,
    dim: int,
    kind: str,
    rng: np.random.Generator,
    means: np.ndarray = GAUSS_MEANS,
    stds: np.ndarray | float = GAUSS_STD,
    levels: np.ndarray = DISCRETE_PROBS,
):
    """(n_regions, dim) observations for regions of the given classes.

    Row c of ``means`` / ``stds`` is the Gaussian of class c's informative dimensions (terrain
    worlds: one class per distinct observation distribution of their terrains), row c of
    ``levels`` the distribution over the discrete levels; the defaults are the paper's two
    classes (0 normal, 1 slippery). Dimensions beyond the informative ones are noise.
    """
    if kind not in OBS_KINDS:
        raise OrlError(f"unknown observation kind {kind!r}: use one of {', '.join(OBS_KINDS)}")
    if dim < 1:
        raise OrlError(f"observation dimension {dim} must be at least 1")
    classes = np.asarray(classes, dtype=np.int64)
    means = np.asarray(means, dtype=float)
    n, k = len(classes), min(means.shape[1], dim)
    if kind == "gaussian":
        std = np.asarray(stds, dtype=float)
        std = std[classes, :k] if std.ndim == 2 else std
        info = means[classes, :k] + std * rng.standard_normal((n, k))
        noise = rng.standard_normal((n, dim - k))
        return np.hstack([info, noise])
    levels = np.asarray(levels, dtype=float)
    cum = levels[classes].cumsum(axis=1)
    info = (rng.random((n, k, 1)) > cum[:, None, :]).sum(axis=2)
    noise = rng.integers(0, levels.shape[1], size=(n, dim - k))
    return np.hstack([info, noise]).astype(np.int64)
