"""Outcome classes that lead to the same next state: what no data can tell apart.

A model of a world is a distribution over next states; where two outcome classes of a state
lead to one cell (a bounce into a wall and "stay"; two moves into one teleport; Taxi's blocked
move and no-op), their mass is merged onto the class that stands for that next state.
"""

from __future__ import annotations

import numpy as np


def first_of_same(dest: np.ndarray) -> np.ndarray:
    """(L, K): for each outcome of each state the first outcome with the same next state."""
    return np.argmax(dest[:, :, None] == dest[:, None, :], axis=2)


def merge_onto(probs: np.ndarray, canon: np.ndarray) -> np.ndarray:
    """(L, A, K) ``probs`` with the mass of every outcome moved onto ``canon[l, k]``."""
    merged = np.zeros_like(probs)
    rows = np.arange(len(probs))
    for o in range(probs.shape[-1]):
        np.add.at(merged, (rows, slice(None), canon[:, o]), probs[:, :, o])
    return merged
