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

Time (`Temporal`, LEAP optimizer): keypoints are a clip in time order, and by default
(`clip`) the solver minimises the whole clip's energy with its temporal term (velocity and
acceleration penalties, `hand_energy`), so q is smooth (benchmarks/retarget_hand.py measures
it against dex-retargeting on the real hand video). That is offline: frame t sees the frames after it. For live use, `causal` solves frame by
frame against the two solutions before it (`LiveRetargeter`, warm-started from the last) and
low-passes q with a causal filter (`CausalFilter`: exponential or One-Euro): the output at t
depends on the inputs up to t only (invalid frames then hold the last output). `none` solves
every frame on its own (an unordered batch of hands).
"""

from __future__ import annotations

import dataclasses
import enum
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from videodex.data.trajectory import Embodiment, HandSide
from videodex.errors import VideodexError
from videodex.geometry.signal import OneEuroFilter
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


class Temporal(enum.StrEnum):
    """How the frames of a clip are tied in time (module docstring)."""

    CLIP = "clip"  # the whole clip's temporal term (offline, smooth: the default)
    CAUSAL = "causal"  # frame by frame on the past only, then a causal filter (live use)
    NONE = "none"  # every frame on its own (an unordered batch of hands)


class FilterKind(enum.StrEnum):
    """A causal low-pass filter on q."""

    NONE = "none"
    EXPONENTIAL = "exponential"  # y_t = y_{t-1} + alpha (x_t - y_{t-1})
    ONE_EURO = "one_euro"  # Casiez et al. 2012: the cutoff rises with the speed


class HandRetargetError(VideodexError, ValueError):
    """Unusable keypoints (invalid frames under `invalid="raise"`, or no valid frame at all), or a
    bad filter setting."""


@dataclasses.dataclass(frozen=True)
class CausalFilterConfig:
    """A causal filter on q (rad), per joint, at `fps` frames per second.

    exponential: alpha in (0, 1], the weight of the new sample (1: no filtering).
    one_euro: cutoff f_c = min_cutoff_hz + beta * |dq/dt| (beta in Hz per rad/s), the speed
    low-passed at d_cutoff_hz: still joints are smoothed hard, moving ones follow with little
    lag. Defaults: tuned on the real hand video (benchmarks/retarget_hand.py, `live`)."""

    kind: FilterKind = FilterKind.ONE_EURO
    fps: float = 30.0
    alpha: float = 0.5
    min_cutoff_hz: float = 1.0
    beta: float = 0.3
    d_cutoff_hz: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", FilterKind(self.kind))
        if not 0 < self.alpha <= 1:
            raise HandRetargetError(f"alpha must be in (0, 1], got {self.alpha}")
        for name in ("fps", "min_cutoff_hz", "d_cutoff_hz"):
            if not getattr(self, name) > 0:
                raise HandRetargetError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.beta < 0:
            raise HandRetargetError(f"beta must be >= 0, got {self.beta}")


class CausalFilter:
    """Stateful causal filter (`CausalFilterConfig`): `step(x_t)` returns y_t from x_1..x_t."""

    def __init__(self, cfg: CausalFilterConfig | None = None) -> None:
        self.cfg = cfg or CausalFilterConfig()
        self.reset()

    def reset(self) -> None:
        self._y: np.ndarray | None = None
        self._euro = OneEuroFilter(self.cfg)
        self._k = 0  # samples seen: the One-Euro filter's clock is k / fps

    def step(self, x: np.ndarray) -> np.ndarray:
        """x: (D,) -> (D,) filtered (the first sample passes unchanged)."""
        x = np.asarray(x, dtype=np.float64)
        cfg = self.cfg
        if cfg.kind is FilterKind.ONE_EURO:
            self._k += 1
            return self._euro(x, (self._k - 1) / cfg.fps)
        if self._y is None or cfg.kind is FilterKind.NONE:
            self._y = x.copy()
            return x.copy()
        self._y = self._y + cfg.alpha * (x - self._y)
        return self._y.copy()


def causal_filter(q: np.ndarray, cfg: CausalFilterConfig | None = None) -> np.ndarray:
    """Filter a sequence q (T, D) causally: row t depends on rows 0..t only."""
    f = CausalFilter(cfg)
    return np.stack([f.step(row) for row in np.asarray(q, dtype=np.float64)]).reshape(np.shape(q))


# Live (causal) defaults, measured on the real hand video (benchmarks/retarget_hand.py, `live`):
# a frame after fixed history is pulled towards the last solution only (lam_v = 1e-2): an
# acceleration term against two fixed frames acts as a constant-velocity predictor that the
# data term cannot hold back (it drifts); 3 LM iterations from the warm start reach what 6 do.
LIVE_ENERGY = dataclasses.replace(hand_energy.EnergyConfig(), smooth_weight=1e-2, accel_weight=0.0)
LIVE_SOLVER = hand_solver.SolverConfig(independent_iters=3)


class LiveRetargeter:
    """Causal, frame-by-frame LEAP retargeting for a live stream (`Temporal.CAUSAL`).

    Each frame is solved with the energy's temporal term against the two solutions before it
    (held fixed; `hand_solver.solve(history=...)`), starting from its own seed and from the last
    solution (warm start), then low-passed by `CausalFilter`. `step` takes one frame (21, 3) in
    any camera-like frame and returns q (16,) rad within limits; a frame with no usable hand
    holds the last output (the rest pose before the first hand). Defaults: `LIVE_ENERGY`,
    `LIVE_SOLVER`, `CausalFilterConfig()`."""

    def __init__(
        self,
        side: HandSide | str = HandSide.RIGHT,
        energy: hand_energy.EnergyConfig | None = None,
        solver: hand_solver.SolverConfig | None = None,
        filter: CausalFilterConfig | None = None,
    ) -> None:
        self.side = HandSide(side)
        self.energy = energy or LIVE_ENERGY
        self.solver = solver or LIVE_SOLVER
        self.filter = CausalFilter(filter)
        self.reset()

    def reset(self) -> None:
        self._history: list[np.ndarray] = []
        self._out = np.asarray(self.energy.rest_q, dtype=np.float64)
        self.filter.reset()

    def step(self, keypoints: np.ndarray) -> tuple[np.ndarray, bool, float]:
        """One frame (21, 3) -> (q (16,) rad, whether the frame had a usable hand, its key-vector
        energy in m^2 (NaN when held))."""
        hand = human_hand.canonicalize(np.asarray(keypoints)[None], self.side)
        if not hand.valid[0]:
            return self._out.copy(), False, float("nan")
        v_h = hand_energy.human_vectors(hand.points)
        hist = np.stack(self._history) if self._history else None
        res = hand_solver.solve(v_h, self.energy, self.solver, history=hist)
        self._history = [*self._history, res.q[0]][-2:]
        self._out = leap_hand.clip_to_limits(self.filter.step(res.q[0]))
        return self._out.copy(), True, float(res.vector_energy[0])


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
    temporal: Temporal | str = Temporal.CLIP,
    filter: CausalFilterConfig | None = None,
) -> RetargetResult:
    """Retarget a clip of human hand keypoints (T, 21, 3) (see module docstring).

    side: which human hand the keypoints show (left hands are mirrored into the right-hand
    convention). network: a `hand_network.HandNetwork`, a checkpoint path, or None for the
    packaged default (method="network" only). q_init: (T, 16) start for the optimizer.
    temporal: how frames are tied in time (`Temporal`; LEAP optimizer). filter: a causal filter
    on the LEAP q (default: none, except for temporal="causal", which uses
    `CausalFilterConfig()`; kind="none" switches it off there).
    """
    robot, method, invalid = Embodiment(robot), Method(method), InvalidFrames(invalid)
    temporal = Temporal(temporal)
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

    if temporal is Temporal.CAUSAL and method is Method.OPTIMIZE:
        if q_init is not None:
            raise HandRetargetError("q_init has no use with temporal='causal' (warm starts)")
        return _retarget_causal(keypoints, hand.valid, side, energy, solver, filter)
    cfg = energy or hand_energy.EnergyConfig()
    if temporal is Temporal.NONE:
        cfg = dataclasses.replace(cfg, smooth_weight=0.0, accel_weight=0.0)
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
    if temporal is Temporal.CAUSAL:  # the network: per frame, filtered; lost frames held
        filt, out = CausalFilter(filter), np.asarray(cfg.rest_q, dtype=np.float64)
        for i in range(t):
            out = filt.step(q[i]) if hand.valid[i] else out
            q[i] = out
    else:
        q = fill_invalid(q, hand.valid)
        if filter is not None:
            q = causal_filter(q, filter)
    return RetargetResult(leap_hand.clip_to_limits(q), hand.valid, e, robot, method)


def _retarget_causal(
    keypoints: np.ndarray,
    valid: np.ndarray,
    side: HandSide | str,
    energy: hand_energy.EnergyConfig | None,
    solver: hand_solver.SolverConfig | None,
    filter: CausalFilterConfig | None,
) -> RetargetResult:
    live = LiveRetargeter(side, energy, solver, filter)
    kp = human_hand.as_keypoints(keypoints)
    q, e = np.zeros((len(kp), leap_hand.DOF)), np.full(len(kp), np.nan)
    for i in range(len(kp)):
        q[i], _, e[i] = live.step(kp[i])
    return RetargetResult(q, valid, e, Embodiment.LEAP, Method.OPTIMIZE)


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
