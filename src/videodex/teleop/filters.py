"""Causal filters of the teleoperation loop: the online gripper hysteresis.

The One-Euro filter itself is `videodex.geometry.signal.OneEuroFilter` (shared with the live
hand retargeting).
"""

from __future__ import annotations

import numpy as np

from videodex.retarget import gripper_map


class GripperHysteresis:
    """The play operator of `retarget.gripper_map.apply_hysteresis`, one frame at a time.

    apply_hysteresis runs the operator over a whole sequence from its first value; here its
    state is the last output y, and one step is apply_hysteresis on the pair (the raw value
    whose stretched form is y, the new raw value), so the online output equals the offline one.
    """

    def __init__(self, config: gripper_map.GripperMapConfig) -> None:
        self.config = config
        self._y: float | None = None

    def reset(self) -> None:
        self._y = None

    def __call__(self, raw: float) -> float:
        """raw opening in [0, 1] -> the opening after hysteresis, in [0, 1]."""
        raw = float(np.clip(raw, 0.0, 1.0))
        if self._y is None or self.config.binary:
            seq = np.array([raw]) if self._y is None else np.array([self._y, raw])
            self._y = float(gripper_map.apply_hysteresis(seq, self.config)[-1])
            return self._y
        h = self.config.hysteresis / 2
        prev = (self._y + h) / (1 + 2 * h)  # stretches back to exactly y
        self._y = float(gripper_map.apply_hysteresis(np.array([prev, raw]), self.config)[-1])
        return self._y
