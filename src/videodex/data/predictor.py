"""The seam between methods and tasks: anything that maps a first image and an initial state to a
trajectory is a Predictor. Evaluators (the simulator, the toy world, deployment) only see this.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Predictor(Protocol):
    """images: (B, H, W, 3) uint8 RGB; states: (B, 6 + H) float32 initial wrist + hand.

    Returns (B, T, 6 + H) float32: the open-loop trajectory (wrist 6, then hand H) in robot units.
    """

    def predict_batch(self, images: np.ndarray, states: np.ndarray) -> np.ndarray: ...
