"""Human hand keypoints -> robot hand joints for a whole clip: `retarget_sequence` (the contract).

    keypoints (T, 21, 3), any camera-like frame
      -> human_hand.canonicalize: hand frame (LEAP base axes), reference hand size, validity
      -> LEAP:    10 key vectors -> batched energy solver (method="optimize") or the distilled
                  MLP (method="network") -> q (T, 16) rad within limits
         gripper: closed-form opening with hysteresis -> (T, 1) in [0, 1]

Frames without a usable hand (NaN, all points equal, collapsed palm, a missing detection) are
never retargeted silently: with `invalid="raise"` (default) they raise `HandRetargetError`
naming them; with `invalid="interpolate"` they are filled by linear interpolation between the
nearest valid frames (held at the ends) and reported in `RetargetResult.valid`.
"""

from __future__ import annotations

import dataclasses
import enum
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from videodex.data.trajectory import Embodiment, HandSide
from videodex.retarget import gripper_map, hand_energy, hand_solver, human_hand
from videodex.robots import leap_hand

if TYPE_CHECKING:
    from videodex.retarget.hand_network import HandNetwork


class Method(enum.StrEnum):
    """How the LEAP joints are found: solve the energy, or run the distilled network."""

    OPTIMIZE = "optimize"
    NETWORK = "network"


class InvalidFrames(enum.StrEnum):
    """What to do with frames that carry no usable hand."""

    RAISE = "raise"
    INTERPOLATE = "interpolate"


class HandRetargetError(ValueError):
    """Unusable keypoints (invalid frames under `invalid="raise"`, or no valid frame at all)."""


@dataclasses.dataclass(frozen=True)
class RetargetResult:
    """q: (T, 16) rad or (T, 1) opening; valid: (T,) bool (False = filled frame);
    energy: (T,) m^2 key-vector energy of each frame (NaN for filled frames and the gripper)."""

    q: np.ndarray
    valid: np.ndarray
    energy: np.ndarray
    embodiment: Embodiment
    method: Method


def fill_invalid(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """values (T, D) with rows valid (T,) -> rows of invalid frames linearly interpolated between
    the nearest valid frames (constant beyond the first / last one). Needs one valid frame."""
    t = np.arange(values.shape[0])
    out = np.array(values, dtype=np.float64, copy=True)
    if valid.all():
        return out
    for d in range(values.shape[1]):
        out[~valid, d] = np.interp(t[~valid], t[valid], values[valid, d])
    return out


def _valid_or_raise(valid: np.ndarray, invalid: InvalidFrames) -> None:
    bad = np.flatnonzero(~valid)
    if bad.size == len(valid):
        raise HandRetargetError(
            f"no usable hand in any of the {len(valid)} frames (NaN, degenerate or missing)"
        )
    if bad.size and invalid is InvalidFrames.RAISE:
        shown = ", ".join(str(i) for i in bad[:10]) + (" ..." if bad.size > 10 else "")
        raise HandRetargetError(
            f"{bad.size} of {len(valid)} frames have no usable hand (NaN, all points equal, "
            f"collapsed palm or missing): frames {shown}; pass invalid='interpolate' to fill them"
        )


def retarget(
    keypoints: np.ndarray,
    robot: Embodiment | str = Embodiment.LEAP,
    method: Method | str = Method.OPTIMIZE,
    *,
    side: HandSide | str = HandSide.RIGHT,
    energy: hand_energy.EnergyConfig | None = None,
    solver: hand_solver.SolverConfig | None = None,
    gripper: gripper_map.GripperMapConfig | None = None,
    network: HandNetwork | str | Path | None = None,
    invalid: InvalidFrames | str = InvalidFrames.RAISE,
    q_init: np.ndarray | None = None,
) -> RetargetResult:
    """Retarget a clip of human hand keypoints (T, 21, 3) (see module docstring).

    side: which human hand the keypoints show (left hands are mirrored into the right-hand
    convention). network: a `hand_network.HandNetwork`, a checkpoint path, or None for the
    packaged default (method="network" only). q_init: (T, 16) start for the optimizer.
    """
    robot, method, invalid = Embodiment(robot), Method(method), InvalidFrames(invalid)
    hand = human_hand.canonicalize(keypoints, side)
    _valid_or_raise(hand.valid, invalid)
    t = hand.valid.shape[0]
    if robot is Embodiment.GRIPPER:
        if method is not Method.OPTIMIZE:
            raise HandRetargetError(
                "the gripper opening is a closed-form mapping; use method='optimize' for it"
            )
        raw = gripper_map.raw_opening(hand.points, gripper)
        raw = fill_invalid(raw[:, None], hand.valid)[:, 0]
        opening = gripper_map.apply_hysteresis(raw, gripper)[:, None]
        return RetargetResult(opening, hand.valid, np.full(t, np.nan), robot, method)

    cfg = energy or hand_energy.EnergyConfig()
    v_h = hand_energy.human_vectors(hand.points[hand.valid])
    q = np.zeros((t, leap_hand.DOF))
    e = np.full(t, np.nan)
    if method is Method.OPTIMIZE:
        init = None if q_init is None else np.asarray(q_init)[hand.valid]
        res = hand_solver.solve(v_h, cfg, solver, q_init=init)
        q[hand.valid], e[hand.valid] = res.q, res.vector_energy
    else:
        from videodex.retarget import hand_network  # imported on demand

        net = hand_network.resolve(network)
        q[hand.valid] = net.predict(hand.points[hand.valid])
        with hand_solver.torch_threads(1):
            e[hand.valid] = hand_energy.frame_energy(q[hand.valid], v_h, cfg, include_reg=False)
    q = leap_hand.clip_to_limits(fill_invalid(q, hand.valid))
    return RetargetResult(q, hand.valid, e, robot, method)


def retarget_sequence(
    keypoints: np.ndarray,
    robot: Embodiment | str = Embodiment.LEAP,
    method: Method | str = Method.OPTIMIZE,
    **kwargs: object,
) -> np.ndarray:
    """The DESIGN.md contract: keypoints (T, 21, 3) in any camera-like frame ->
    (T, 16) LEAP joint angles in rad within limits (robot="leap"), or (T, 1) gripper opening in
    [0, 1] (robot="gripper"). Keyword arguments go to `retarget`."""
    return retarget(keypoints, robot, method, **kwargs).q  # type: ignore[arg-type]
