"""The teleoperated hand: one frame of human keypoints -> the robot hand's target.

- LEAP: `retarget.hand.retarget` on the frame (method network: the distilled MLP, loaded once;
  method optimize: the energy solver warm-started from the previous frame's joints);
- gripper: the opening of `retarget.gripper_map` (fist or pinch closes) on the canonical hand
  (`retarget.human_hand.canonicalize`), through the same play-operator hysteresis, applied
  online (`teleop.filters.GripperHysteresis`). What the human hand did is kept for both robots,
  for the logs and tests: `opening` (the raw opening) and `curl` (the mean fingertip-wrist
  distance of the canonical hand, m: ~0.07 for a fist, ~0.17 open).

A frame without a usable hand (a collapsed palm, NaN) gives None: the caller holds. After a
re-anchor (`blend_from`), the target blends linearly from the held one to the live one over
`blend_s`, so a hand that comes back with other finger poses does not snap the robot's fingers.
"""

from __future__ import annotations

import numpy as np

from videodex.data.trajectory import Embodiment
from videodex.retarget import gripper_map, human_hand
from videodex.retarget.hand import HandRetargetError, Method, retarget
from videodex.robots import leap_hand
from videodex.teleop.config import HandMapConfig
from videodex.teleop.filters import GripperHysteresis


class HandMapper:
    """Keypoints (21, 3) m of one frame -> hand target (H,) (module docstring)."""

    def __init__(self, embodiment: Embodiment | str, config: HandMapConfig) -> None:
        self.embodiment = Embodiment(embodiment)
        self.config = config
        self._net = None
        if self.embodiment is Embodiment.LEAP and config.method is Method.NETWORK:
            from videodex.retarget import hand_network

            self._net = hand_network.resolve(None)  # loaded once, not per frame
        self._q: np.ndarray | None = None
        self._hyst = GripperHysteresis(config.gripper)
        self._blend: tuple[np.ndarray, float] | None = None  # (held target, t of the return)
        self.opening = float("nan")  # the last frame's human opening (raw_opening), both robots
        self.curl = float("nan")  # its mean fingertip-wrist distance (m, reference-size hand)

    def blend_from(self, held: np.ndarray, t: float) -> None:
        """The hand came back at t (s) after a loss: blend from `held` (H,) over blend_s."""
        if self.config.blend_s > 0:
            self._blend = (np.asarray(held, float).copy(), float(t))

    def __call__(self, keypoints_3d: np.ndarray, t: float) -> np.ndarray | None:
        """(H,) target for keypoints (21, 3) seen at t (s), or None (no usable hand)."""
        k = np.asarray(keypoints_3d, float)[None]
        side = self.config.side
        hand = human_hand.canonicalize(k, side)
        if not hand.valid[0]:
            return None
        raw = float(gripper_map.raw_opening(hand.points, self.config.gripper)[0])
        self.opening = raw
        tips = hand.points[0, [8, 12, 16, 20]] - hand.points[0, [0]]
        self.curl = float(np.linalg.norm(tips, axis=-1).mean())
        if self.embodiment is Embodiment.GRIPPER:
            out = np.array([self._hyst(raw)])
        else:
            init = None if self._q is None else self._q[None]
            try:
                res = retarget(k, Embodiment.LEAP, self.config.method, side=side,
                               network=self._net, q_init=init)  # fmt: skip
            except HandRetargetError:
                return None
            out = leap_hand.clip_to_limits(res.q[0])
            self._q = out.copy()
        if self._blend is not None:
            held, t0 = self._blend
            w = (float(t) - t0) / self.config.blend_s
            if w >= 1.0:
                self._blend = None
            else:
                out = held + max(w, 0.0) * (out - held)
        return out
