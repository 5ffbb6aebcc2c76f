"""Recording demonstrations: when a demo starts and stops, and how it is stored.

Start / stop events (`DemoClock`), one of:
- gesture (the default): the hand held still starts a demo and, held still again, stops it.
  Still = the hand is seen and its wrist moves slower than `still_speed` and its keypoints (in
  the hand's own frame: the fingers) slower than `still_finger_speed`, for `hold_s` s in a row.
  A start fires when the hold completes (the demo begins there); a stop fires when the hold
  completes and the demo ends where the stillness began (the hold is cut off). After either
  event the gesture is disarmed until the hand moves (wrist faster than `move_speed` or fingers
  faster than `move_finger_speed`), so one long pause is one event, not a train of them.
- segments (`--segment START:STOP`, file sources): demo k runs over source seconds
  [start_k, stop_k]; the gesture is off.
A source that ends mid-demo ends the demo there. A demo shorter than `min_demo_s` is dropped
(counted in the report). A demo open when the session is stopped by a refusal, a driver error
or a signal is dropped too: the robot did not finish it.

Each finished demo becomes a robot `Trajectory` (`data.trajectory`; source robot): the
commanded wrist (FK of the commanded arm joints: position m + rotation vector relative to the
nominal wrist, unwrapped) and hand of each control tick, resampled to 200 steps by linear
interpolation over the ticks (`robots.joint_plan.control_schedule`, which keeps every value within
the range of the commands, so within limits), with the first image from the policy camera
taken when the demo starts. It is appended to the `data.store.TrajectoryStore` and flushed at
once, so a session killed later keeps every demo finished before.
"""

from __future__ import annotations

import dataclasses
import enum
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import N_STEPS, Embodiment, Source, Task, Trajectory
from videodex.geometry.so3 import unwrap_rotvecs
from videodex.robots.joint_plan import control_schedule
from videodex.teleop.config import GestureConfig


class EventKind(enum.StrEnum):
    START = "start"
    STOP = "stop"


@dataclasses.dataclass(frozen=True)
class Event:
    """kind; t: when the demo starts / ends (s, source clock)."""

    kind: EventKind
    t: float


class DemoClock:
    """Start / stop events from the gesture or the segments (module docstring)."""

    def __init__(self, config: GestureConfig) -> None:
        self.config = config
        self.recording = False
        self._still_since: float | None = None
        self._armed = True
        self._next_segment = 0

    @property
    def uses_segments(self) -> bool:
        return bool(self.config.segments)

    def update(
        self, t: float, visible: bool, wrist_speed: float, finger_speed: float
    ) -> Event | None:
        """One frame at t (s): is the hand seen, and its wrist / finger speeds (m/s)."""
        c = self.config
        if self.uses_segments:
            if self.recording and t >= c.segments[self._next_segment][1]:
                self.recording = False
                self._next_segment += 1
                return Event(EventKind.STOP, t)
            if not self.recording and self._next_segment < len(c.segments):
                a, b = c.segments[self._next_segment]
                if a <= t < b:
                    self.recording = True
                    return Event(EventKind.START, t)
            return None
        still = visible and wrist_speed < c.still_speed and finger_speed < c.still_finger_speed
        moving = visible and (wrist_speed > c.move_speed or finger_speed > c.move_finger_speed)
        if moving:
            self._armed = True
        if not still:
            self._still_since = None
            return None
        if self._still_since is None:
            self._still_since = t
        if not self._armed or t - self._still_since < c.hold_s:
            return None
        self._armed = False
        self.recording = not self.recording
        if self.recording:
            return Event(EventKind.START, t)
        return Event(EventKind.STOP, self._still_since)


@dataclasses.dataclass
class DemoBuffer:
    """The ticks of one demo in progress: t (s), wrist (6,), hand (H,) per tick."""

    t0: float
    image: np.ndarray
    t: list[float] = dataclasses.field(default_factory=list)
    wrist: list[np.ndarray] = dataclasses.field(default_factory=list)
    hand: list[np.ndarray] = dataclasses.field(default_factory=list)
    lost: int = 0

    def add(self, t: float, wrist: np.ndarray, hand: np.ndarray, hand_seen: bool) -> None:
        self.t.append(float(t))
        self.wrist.append(np.asarray(wrist, float).copy())
        self.hand.append(np.asarray(hand, float).copy())
        self.lost += 0 if hand_seen else 1


def to_trajectory(
    buf: DemoBuffer,
    t_end: float,
    embodiment: Embodiment,
    task: Task,
    provenance: dict[str, Any],
    n_steps: int = N_STEPS,
) -> Trajectory | None:
    """The ticks of `buf` up to t_end (s) -> a Trajectory of n_steps (None: under 2 ticks)."""
    t = np.asarray(buf.t)
    keep = t <= t_end + 1e-9
    if keep.sum() < 2:
        return None
    wrist = np.stack(buf.wrist)[keep]
    wrist[:, 3:] = unwrap_rotvecs(wrist[:, 3:])
    hand = np.stack(buf.hand)[keep]
    steps = control_schedule(np.concatenate([wrist, hand], axis=1), n_steps)
    prov = {
        **provenance,
        "teleop": {
            **provenance.get("teleop", {}),
            "t_start": float(t[keep][0]),
            "t_stop": float(t[keep][-1]),
            "duration_s": float(t[keep][-1] - t[keep][0]),
            "ticks": int(keep.sum()),
            "lost_ticks": int(buf.lost),
        },
    }
    return Trajectory(
        wrist=steps[:, :6],
        hand=steps[:, 6:],
        image=buf.image,
        task=task,
        embodiment=embodiment,
        source=Source.ROBOT,
        provenance=prov,
    )


class DemoRecorder:
    """Buffers the open demo and stores the finished ones in `dataset` (created if absent).
    provenance: what every demo's provenance holds (session, source, backend, config)."""

    def __init__(
        self,
        dataset: str | Path,
        embodiment: Embodiment,
        task: Task,
        gesture: GestureConfig,
        provenance: dict[str, Any] | None = None,
    ) -> None:
        self.path = Path(dataset)
        self.embodiment, self.task, self.config = Embodiment(embodiment), Task(task), gesture
        self.provenance = provenance or {}
        self.session = time.strftime("%Y%m%d-%H%M%S") + "-" + uuid.uuid4().hex[:6]
        self.buffer: DemoBuffer | None = None
        self.saved: list[dict[str, Any]] = []
        self.dropped: list[dict[str, Any]] = []
        self._store: TrajectoryStore | None = None

    @property
    def recording(self) -> bool:
        return self.buffer is not None

    def start(self, t: float, image: np.ndarray) -> None:
        self.buffer = DemoBuffer(float(t), np.ascontiguousarray(image))

    def add(self, t: float, wrist: np.ndarray, hand: np.ndarray, hand_seen: bool) -> None:
        if self.buffer is not None:
            self.buffer.add(t, wrist, hand, hand_seen)

    def stop(self, t_end: float, why: str = "stop event") -> str | None:
        """End the open demo at t_end (s); store it (flushed) -> its episode id, or None if it
        was dropped (too short)."""
        buf, self.buffer = self.buffer, None
        if buf is None:
            return None
        duration = t_end - buf.t0
        if duration < self.config.min_demo_s or len(buf.t) < 2:
            self.dropped.append({"t_start": buf.t0, "t_stop": t_end,
                                 "reason": f"{duration:.2f} s < min_demo_s"})  # fmt: skip
            return None
        eid = f"teleop-{self.session}-{len(self.saved):03d}"
        prov = {**self.provenance, "episode_id": eid}
        prov["teleop"] = {**prov.get("teleop", {}), "ended_by": why}
        traj = to_trajectory(buf, t_end, self.embodiment, self.task, prov)
        if traj is None:
            self.dropped.append({"t_start": buf.t0, "t_stop": t_end, "reason": "under 2 ticks"})
            return None
        if self._store is None:
            self._store = TrajectoryStore(self.path, create=True)
        self._store.append(traj, eid)
        self._store.flush()
        self.saved.append({"episode_id": eid, **{k: traj.provenance["teleop"][k] for k in
                           ("t_start", "t_stop", "duration_s", "ticks", "lost_ticks")}})  # fmt: skip
        return eid

    def abort(self, why: str) -> None:
        """Drop the open demo (the session stopped before it finished)."""
        if self.buffer is not None:
            self.dropped.append({"t_start": self.buffer.t0, "t_stop": None, "reason": why})
            self.buffer = None

    def close(self) -> None:
        if self._store is not None:
            self._store.flush()
            self._store = None
