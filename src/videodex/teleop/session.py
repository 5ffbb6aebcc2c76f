"""A teleoperation session: frames in, commands out through the safety layer, demos recorded.

    result = teleop(TeleopConfig(source="hand.mp4", robot="leap", backend="sim"), out_dir)

Steps:
1. build the backend's robot as `videodex deploy` does (`deploy.executor.make_robot`: sim on a
   seeded `deploy.sim_robot` world, dry-run logger, xArm6 + LEAP / gripper drivers), connect,
   read the measured state (it must be finite): teleoperation starts from where the robot is;
2. per frame (`teleop.pipeline.TargetPipeline`): detect the hand, filter, retarget the fingers,
   map the wrist, IK, filter the joint targets; then the rate-limited follower
   (`teleop.motion.MotionLimiter`) gives the command, the safety layer checks it
   (`teleop.motion.CommandChecker`), and it is sent; the state is read back, the drivers checked,
   and the watchdog (`deploy.watchdog`) checks the feedback and the loop's timing. One command
   per frame: the control rate is the source's frame rate (or `rate_hz`);
3. recording (`teleop.demos`): start / stop events, each finished demo stored at once;
4. the run folder: frames / recording logs, the sim video (teleop.mp4), report.md and
   summary.json (`teleop.report`).

The one stop path, as a deployment's (`deploy.executor`): any refusal, driver error, watchdog
trip, signal (`deploy.guard.StopGuard`) or loss of the terminal stops the arm, holds the hand
(`relax_on_stop`: relaxes it), drops the unfinished demo, writes the report with the reason,
and re-raises. The end of a file source stops the robot the same way with status done.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.trajectory import Embodiment
from videodex.deploy import camera as cam
from videodex.deploy.executor import DeployConfig, make_robot, stop_record
from videodex.deploy.guard import Interrupted, StopGuard
from videodex.deploy.interface import Backend, Robot
from videodex.deploy.planner import Kinematics
from videodex.deploy.rate import RateLimiter
from videodex.deploy.record import Recording
from videodex.deploy.watchdog import Watchdog
from videodex.perception.detectors import Detector, DetectorKind, make_detector
from videodex.sim.scene import IMAGE_SIZE, POLICY_CAMERA
from videodex.teleop.config import TeleopConfig
from videodex.teleop.demos import DemoClock, DemoRecorder, EventKind
from videodex.teleop.motion import CommandChecker, MotionLimiter
from videodex.teleop.pipeline import TargetPipeline
from videodex.teleop.report import FrameLog, write_report
from videodex.teleop.source import SourceKind, open_source

log = logging.getLogger(__name__)


@dataclasses.dataclass
class TeleopResult:
    """status: done; out_dir; summary (also summary.json); frames: the frame log's arrays
    (`teleop.report`); demos: the episode ids stored."""

    status: str
    out_dir: Path
    summary: dict[str, Any]
    frames: dict[str, np.ndarray]
    demos: list[str]


class PolicyImages:
    """First images of recorded demos from the policy camera: the sim world's (for dry-run its
    posture is set to the commanded one first), or a real camera (a file read once; a device
    read by a grabber thread, so taking an image never stalls the control loop)."""

    def __init__(self, spec: cam.CameraSpec, sim_env, embodiment: Embodiment, driven: bool) -> None:
        self.spec, self.env, self.embodiment, self.driven = spec, sim_env, embodiment, driven
        self._still: np.ndarray | None = None
        self._device = None
        if spec.kind is cam.CameraKind.FILE:
            self._still = cam.read_file(spec.where)
        elif spec.kind is cam.CameraKind.DEVICE:
            from videodex.teleop.source import DeviceSource

            self._device = DeviceSource(spec.where, width=10_000)
            self._frames = iter(self._device)

    def image(self, arm: np.ndarray, hand: np.ndarray) -> np.ndarray:
        if self._still is not None:
            return self._still
        if self._device is not None:
            return next(self._frames).image
        if not self.driven:  # dry-run: show the commanded posture in the sim world
            import mujoco

            from videodex.robots.assembly import set_hand_state

            env = self.env
            env.data.qpos[env.arm_qadr] = arm
            set_hand_state(env.model, env.data, env.names, hand)
            mujoco.mj_forward(env.model, env.data)
        return self.env.first_image(IMAGE_SIZE, POLICY_CAMERA)

    def close(self) -> None:
        if self._device is not None:
            self._device.close()


def _deploy_config(config: TeleopConfig, rate_hz: float) -> DeployConfig:
    """The DeployConfig `deploy.executor.make_robot` builds the backend from."""
    return DeployConfig(backend=config.backend, rate_hz=rate_hz, confirm=True, task=config.task,
                        episode=config.episode, seed=config.seed, split=config.split,
                        preview_video=False, plots=False, limits=config.limits,
                        xarm=config.xarm, leap=config.leap,
                        relax_on_stop=config.relax_on_stop)  # fmt: skip


def teleop(
    config: TeleopConfig,
    out_dir: str | Path,
    *,
    robot: Robot | None = None,
    detector: Detector | None = None,
    guard: StopGuard | None = None,
    say: Callable[[str], None] = log.info,
) -> TeleopResult:
    """Run one session (module docstring). robot: a ready Robot (tests pass drivers on fakes),
    else `deploy.executor.make_robot`; detector: a ready detector, else the config's; guard:
    the signal / terminal guard. Raises CommandRefused / SafetyViolation / DriverError /
    DeployError / Interrupted / KeyboardInterrupt after stopping the robot; the run folder then
    holds the report."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    emb = config.robot
    summary: dict[str, Any] = {"status": "started", "backend": config.backend.value,
                               "robot": emb.value, "source": config.source,
                               "detector": config.detector.value, "config": config.to_dict(),
                               "files": []}  # fmt: skip
    guard = guard if guard is not None else StopGuard()
    frames, rec = FrameLog(), Recording(emb.hand_dim)
    parts: dict[str, Any] = {}
    with guard:
        try:
            _run(config, out, summary, frames, rec, parts, robot, detector, guard, say)
            guard.stopping()
            parts["robot"].stop(relax=config.relax_on_stop)
            recorder = parts.get("recorder")
            if recorder is not None and recorder.recording:
                recorder.stop(parts["last_t"], "end of the source")
            summary["status"] = "done"
            summary["stop"] = stop_record(config, guard, len(rec), "the source ended")
            if config.backend is Backend.SIM:
                summary["sim_success"] = bool(parts["sim_env"].success())
            return _finish(out, summary, frames, rec, parts)
        except BaseException as exc:
            guard.stopping()  # from here on, signals are recorded, never raised
            if parts.get("robot") is not None:
                try:
                    parts["robot"].stop(relax=config.relax_on_stop)
                except Exception as stop_exc:  # report both; the original error is re-raised
                    log.error("stopping the robot failed: %s", stop_exc)
                    summary["stop_error"] = f"{type(stop_exc).__name__}: {stop_exc}"
            if summary["status"] == "running":
                summary["status"] = "aborted"
            elif summary["status"] != "done":
                interrupted = isinstance(exc, Interrupted | KeyboardInterrupt)
                summary["status"] = "interrupted" if interrupted else "refused"
            summary["reason"] = f"{type(exc).__name__}: {exc}"
            summary["stop"] = stop_record(config, guard, len(rec), summary["reason"], exc)
            if parts.get("recorder") is not None:
                parts["recorder"].abort(f"session stopped: {summary['reason']}")
            _finish(out, summary, frames, rec, parts)
            raise
        finally:
            for key in ("robot", "images", "detector", "source", "sim_env"):
                part = parts.pop(key, None)
                if part is not None:
                    try:
                        part.close()
                    except Exception as e:  # closing must not hide the session's outcome
                        log.warning("closing the %s failed: %s", key, e)


def _run(config, out, summary, frames, rec, parts, robot, detector, guard, say) -> None:
    emb, b = config.robot, config.backend
    kin = Kinematics(emb, config.limits)
    source = parts["source"] = open_source(config.source, width=config.width,
                                           start=config.start, stop=config.stop)  # fmt: skip
    rate = float(config.rate_hz or source.rate)
    summary.update(source_kind=source.kind.value, source_rate_hz=source.rate, rate_hz=rate)
    spec = None
    if config.record:
        spec = cam.parse_camera(
            config.camera, cam.CameraKind.DEVICE if b.real else cam.CameraKind.SIM
        )
    sim_env = None
    if b is Backend.SIM or (spec is not None and spec.kind is cam.CameraKind.SIM):
        from videodex.deploy.sim_robot import make_sim_env

        sim_env = parts["sim_env"] = make_sim_env(config.task, emb, config.episode, config.seed,
                                                  config.split)  # fmt: skip
    if robot is None:
        robot = make_robot(_deploy_config(config, rate), emb, out, sim_env, kin)
    parts["robot"] = robot
    robot.connect()
    state = robot.read()
    Watchdog(emb, config.limits).check_finite(0, state)
    q0, h0 = np.asarray(state.arm_q, float), np.asarray(state.hand_q, float)
    if detector is None:
        opts = dict(config.detector_options)
        if config.detector is DetectorKind.MEDIAPIPE:
            opts.setdefault("max_num_hands", 1)
            opts.setdefault("mirrored", config.mirrored)
        detector = make_detector(config.detector, **opts)
    parts["detector"] = detector
    detector.open(getattr(source, "path", None), source.info)
    recorder = clock = None
    if config.record:
        parts["images"] = PolicyImages(spec, sim_env, emb, driven=b is Backend.SIM)
        recorder = parts["recorder"] = DemoRecorder(
            config.record, emb, config.task, config.gesture,
            {"teleop": {"source": config.source, "backend": b.value, "rate_hz": rate,
                        "camera": spec.kind.value if spec.kind is not cam.CameraKind.SIM
                        else POLICY_CAMERA, "detector": config.detector.value,
                        "config": config.to_dict()}},
        )  # fmt: skip
        clock = DemoClock(config.gesture)
        summary["demos"] = {"dataset": str(config.record), "saved": recorder.saved,
                            "dropped": recorder.dropped}  # fmt: skip
    realtime = b.real or (b is Backend.DRY_RUN and config.realtime)
    paced_by_source = source.kind is SourceKind.DEVICE
    summary["paced"] = realtime or paced_by_source
    video = None
    if b is Backend.SIM and config.video:
        from videodex.teleop.video import RunVideo

        video = parts["video"] = RunVideo(out / "teleop.mp4", sim_env, rate)
    pipe = None
    limiter = MotionLimiter(kin, q0, h0, rate, config.limiter)
    checker = CommandChecker(kin, rate, q0, h0)
    watchdog = Watchdog(emb, config.limits, paced=realtime)
    sleep = time.sleep if realtime and not paced_by_source else (lambda _s: None)
    pacer = RateLimiter(rate, sleep=sleep)
    tick_limit = 1.0 / rate + config.limits.max_loop_lateness_s
    summary["status"] = "running"
    say(f"teleop: {source.kind.value} {config.source} at {rate:.1f} Hz -> {emb.value} on {b.value}"
        + (f", recording into {config.record}" if config.record else ""))  # fmt: skip
    late, t_start = 0.0, time.perf_counter()
    stats = parts["stats"] = {"t_start": t_start, "loss": [0.0, 0.0, None], "clipped": 0,
                              "checker": checker, "pacer": pacer}  # fmt: skip
    loss = stats["loss"]  # longest, current (s), t of the last frame
    for k, frame in enumerate(source):
        if pipe is None:
            size = (frame.image.shape[1], frame.image.shape[0])
            pipe = parts["pipeline"] = TargetPipeline(config, detector, kin, q0, h0, size)
        if realtime:
            guard.arm_timer(tick_limit, k)  # a tick that blocks is abandoned at the limit
        tg = pipe.step(frame.image, frame.t, frame.index)
        t_map = time.perf_counter()
        arm, hand = limiter.step(tg.joints[:6], tg.joints[6:])
        wrist_cmd = checker.check(k, arm, hand)
        with guard.io():  # a signal waits for the end of the tick's I/O
            robot.command(arm, hand)
            t_cmd = time.perf_counter()
            state = robot.read()
            rec.append(k / rate, arm, hand, state, late)
            robot.check()
        guard.check()
        now = time.perf_counter() - t_start if realtime else k / rate
        watchdog.check(k, state, arm, now)
        if limiter.at_rest:
            checker.rest()
        t_done = time.perf_counter()
        if loss[2] is not None and not tg.seen:
            loss[1] += frame.t - loss[2]
            loss[0] = max(loss[0], loss[1])
        elif tg.seen:
            loss[1] = 0.0
        loss[2] = frame.t
        stats["clipped"] += int(tg.seen and pipe.wrist.clipped_m > 1e-9)
        if clock is not None:
            ev = clock.update(frame.t, tg.seen, tg.wrist_speed, tg.finger_speed)
            if ev is not None and ev.kind is EventKind.START:
                recorder.start(ev.t, parts["images"].image(arm, hand))
                say(f"demo {len(recorder.saved) + 1}: recording from {ev.t:.2f} s")
            recorder.add(frame.t, wrist_cmd, hand, tg.seen)
            if ev is not None and ev.kind is EventKind.STOP:
                eid = recorder.stop(ev.t)
                say(f"demo stopped at {ev.t:.2f} s: " + (f"stored as {eid}" if eid else "dropped"))
        parts["last_t"] = frame.t
        if video is not None:
            label = f"t={frame.t:.2f}s " + ("hand" if tg.seen else "NO HAND (holding)")
            video.write(frame.image, tg.keypoints_2d, label + (" REC" if _rec(recorder) else ""))
        t_video = time.perf_counter()
        latency = 1e3 * (t_cmd - frame.t_wall)
        frames.append(t=frame.t, hand_seen=float(tg.seen), recording=float(_rec(recorder)),
                      latency_ms=latency, detect_ms=1e3 * tg.detect_s, map_ms=1e3 * tg.map_s,
                      command_ms=1e3 * (t_done - t_map), record_ms=1e3 * (t_video - t_done),
                      opening=tg.opening, curl=tg.curl, wrist_speed=tg.wrist_speed,
                      finger_speed=tg.finger_speed, wrist_cam=tg.wrist_cam,
                      wrist_raw=tg.wrist_raw, wrist_target=tg.wrist, wrist_cmd=wrist_cmd,
                      hand_target=tg.hand, hand_cmd=hand, arm_cmd=arm)  # fmt: skip
        if k % config.print_every == 0:
            wall = time.perf_counter() - t_start
            say(f"frame {k} t={frame.t:.2f}s latency {latency:.1f} ms rate "
                f"{(k + 1) / max(wall, 1e-9):.1f} Hz hand {'seen' if tg.seen else 'LOST'}"
                + (" REC" if _rec(recorder) else ""))  # fmt: skip
        late = pacer.sleep()
        watchdog.check_lateness(k, late)
    guard.disarm_timer()
    stats["t_end"] = time.perf_counter()


def _rec(recorder) -> bool:
    return recorder is not None and recorder.recording


def _summarise(summary: dict[str, Any], frames: FrameLog, parts: dict[str, Any]) -> None:
    """Timing, detection and safety figures of the frames run so far."""
    stats = parts.get("stats")
    if stats is None:
        return
    pacer = stats["pacer"]
    wall = stats.get("t_end", time.perf_counter()) - stats["t_start"]
    summary["timing"] = {**frames.timing(wall), "max_lateness_s": pacer.max_lateness,
                         "overruns": pacer.overruns}  # fmt: skip
    seen = frames.arrays()["hand_seen"]
    pipe = parts.get("pipeline")
    summary["detection"] = {
        "seen_fraction": float(seen.mean()) if len(seen) else 0.0,
        "longest_loss_s": stats["loss"][0],
        "reanchors": pipe.wrist.reanchors if pipe else 0,
        "clipped_frames": stats["clipped"],
        "ik_held_frames": pipe.ik_held if pipe else 0,
    }
    summary["safety"] = {"commands_checked": stats["checker"].checked}


def _finish(out: Path, summary, frames: FrameLog, rec: Recording, parts) -> TeleopResult:
    _summarise(summary, frames, parts)
    video = parts.pop("video", None)
    if video is not None:
        path = video.close()
        if path is not None:
            summary["files"].append(str(path))
    robot = parts.get("robot")
    if robot is not None and robot.notes:
        summary["notes"] = robot.notes
    recorder = parts.get("recorder")
    if recorder is not None:
        recorder.close()
    summary["files"] += [str(p) for p in frames.save(out)]
    if len(rec):
        summary["files"] += [str(p) for p in rec.save(out)]
        summary["tracking"] = rec.tracking_error()
    summary["recorded_ticks"] = len(rec)
    summary["files"].append(str(out / "summary.json"))
    write_report(out, summary)
    demos = [d["episode_id"] for d in recorder.saved] if recorder is not None else []
    return TeleopResult(summary["status"], out, summary, frames.arrays(), demos)
