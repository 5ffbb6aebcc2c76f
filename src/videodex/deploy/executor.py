"""The open-loop executor: first image -> predicted trajectory -> checked plan -> preview ->
confirmation -> execution at a steady rate -> recording and report.

    result = deploy(predictor, DeployConfig(backend="sim"), out_dir, checkpoint="policy.pt")

Steps:
1. build the backend's robot (`make_robot`), connect, read the measured state (it must be
   finite); the policy's initial state is the wrist of the measured arm posture (FK) and the
   measured hand;
2. capture the first image (`videodex.deploy.camera`), predict one (T, 6 + H) trajectory;
3. plan and check it (`videodex.deploy.planner.make_plan`), then the commands at the control
   rate (`make_schedule`: the step of each command is bounded whatever the rate): a violation
   raises before anything moves (the report says why);
4. preview (rendered plan and plots) and ask for confirmation unless `config.confirm`;
5. execute: the T steps are spread over `duration` s and linearly interpolated at `rate_hz`
   (as the simulator does), one command per tick, then the last target is held `settle` s.
   Every tick reads the state back, checks the drivers and the watchdog
   (`videodex.deploy.watchdog`: finite, fresh, tracking feedback; a loop on time), and records
   it. With `config.replan.every` K < 200 (closed loop, `videodex.deploy.replan`) a new image
   is grabbed and a new plan predicted every K rows, spliced in and checked whole (step 3's
   checks) before the first of its commands is sent; a replan that fails stops the robot.

The one stop path: any error, violation, signal (`videodex.deploy.guard`: SIGINT, SIGTERM,
SIGHUP, SIGQUIT, SIGPIPE, ...) or loss of the terminal sets the arm to its stop state and holds
the hand (relaxes it with `relax_on_stop`), saves what was recorded, writes the report with the
reason, and re-raises. A finished run stops the robot the same way.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.predictor import Predictor
from videodex.data.trajectory import N_STEPS, Embodiment
from videodex.deploy import camera as cam
from videodex.deploy import record
from videodex.deploy.guard import Interrupted, StopGuard
from videodex.deploy.interface import Backend, DeployError, Robot
from videodex.deploy.leap import LeapConfig
from videodex.deploy.planner import JointPlan, Kinematics, Schedule, make_plan, make_schedule
from videodex.deploy.rate import RateLimiter
from videodex.deploy.safety import SafetyLimits
from videodex.deploy.watchdog import Watchdog
from videodex.deploy.xarm import XArmConfig
from videodex.policy.replan import ReplanConfig
from videodex.robots.assembly import hand_open

log = logging.getLogger(__name__)


class ArmMode(enum.StrEnum):
    """How arm targets are streamed: joint angles (set_servo_angle_j) or flange poses
    (set_servo_cartesian)."""

    JOINT = "joint"
    POSE = "pose"


@dataclasses.dataclass(frozen=True)
class DeployConfig:
    """backend; rate_hz: control ticks per s; duration: s over which the T steps run; settle: s
    the last target is held; arm_mode; confirm: skip the confirmation prompt; camera: see
    `videodex.deploy.camera.parse_camera` (None: the sim camera where there is one);
    task / episode / seed / split: the sim world (backend sim; dry-run with the sim camera);
    preview_video: also write preview.mp4; plots: write the PNG plots (trajectory, joints,
    tracking; matplotlib takes seconds); realtime: pace the dry-run at rate_hz (real robots are
    always paced, the simulator never: it keeps its own time). extrinsics: a calibration file
    of the real camera's pose in the robot base frame (`videodex.robots.cameras`); it must
    match the pose of the camera the policy learned from within camera_tolerance (m, deg), or
    the deployment stops before predicting. The sim camera renders the policy's camera.
    relax_on_stop: on any stop, relax the hand (torque off / gripper disabled) instead of
    holding it where it was commanded (which keeps a grasped object). Pose mode is refused on
    real robots: their controller would run its own IK, unchecked."""

    backend: Backend = Backend.SIM
    rate_hz: float = 50.0
    duration: float = 8.0
    settle: float = 0.5
    arm_mode: ArmMode = ArmMode.JOINT
    confirm: bool = False
    camera: str | None = None
    task: str = "pick"
    episode: int = 0
    seed: int = 1000
    split: str = "test"
    preview_video: bool = True
    realtime: bool = True
    plots: bool = True
    limits: SafetyLimits = dataclasses.field(default_factory=SafetyLimits)
    xarm: XArmConfig = dataclasses.field(default_factory=XArmConfig)
    leap: LeapConfig = dataclasses.field(default_factory=LeapConfig)
    extrinsics: str | None = None
    camera_tolerance: tuple[float, float] = (0.03, 5.0)
    relax_on_stop: bool = False
    # closed loop (`videodex.deploy.replan`): every `replan.every` rows (>= 200: open loop) a new
    # image and plan, checked as the first one before any of it is sent
    replan: ReplanConfig = dataclasses.field(default_factory=ReplanConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "backend", Backend(self.backend))
        object.__setattr__(self, "arm_mode", ArmMode(self.arm_mode))
        if self.backend.real and self.arm_mode is ArmMode.POSE:
            raise ValueError(
                f"DeployConfig: arm_mode pose is refused on {self.backend.value}: the xArm "
                "controller would solve its own IK, and the safety checks ran in joint space on "
                "ours; use arm_mode joint (--arm-mode joint), which sends the checked joints"
            )
        if not 1.0 <= self.rate_hz <= 1000.0:
            raise ValueError(f"DeployConfig.rate_hz must be in [1, 1000] Hz, got {self.rate_hz}")
        if self.duration <= 0 or self.settle < 0:
            raise ValueError(f"DeployConfig: duration > 0 and settle >= 0 s: {self}")
        if self.leap.current_limit_ma >= self.limits.hand_current_limit_ma:
            raise ValueError(
                f"DeployConfig: the LEAP servo current limit {self.leap.current_limit_ma} mA must "
                f"be below the safety abort level {self.limits.hand_current_limit_ma} mA"
            )

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass
class DeployResult:
    """status: done | declined; out_dir; plan; recording; summary (also summary.json)."""

    status: str
    out_dir: Path
    plan: JointPlan
    recording: record.Recording
    summary: dict[str, Any]


def policy_camera(predictor) -> str:
    """The camera name the predictor's policy learned from ("head" when it does not say)."""
    cfg = getattr(predictor, "cfg", None)
    return str(getattr(cfg, "camera", None) or "head")


def check_camera(config: DeployConfig, predictor) -> dict[str, Any]:
    """Compare the calibrated camera (config.extrinsics) with the policy's camera pose.

    Returns what was checked; raises DeployError when they differ by more than the tolerance,
    or when the extrinsics file cannot be read."""
    from videodex.robots.cameras import CameraError, CameraPose, camera_pose, load_extrinsics

    cfg = getattr(predictor, "cfg", None)
    name = policy_camera(predictor)
    raw = getattr(cfg, "camera_pose", None)
    try:
        want = CameraPose.from_dict(raw) if raw else camera_pose(name)
    except CameraError as e:
        raise DeployError(f"the policy's camera {name!r}: {e}") from e
    if config.extrinsics is None:
        note = ("not checked: no --extrinsics given; the policy expects its camera at "
                f"{list(want.pos)} looking at {list(want.target)} (robot base frame, m)")  # fmt: skip
        return {"camera": name, "status": "unchecked", "note": note}
    try:
        have = load_extrinsics(config.extrinsics)
    except CameraError as e:
        raise DeployError(str(e)) from e
    dp, da = have.distance_to(want)
    tol_p, tol_a = config.camera_tolerance
    if dp > tol_p or da > tol_a:
        raise DeployError(
            f"camera {config.extrinsics}: {dp * 100:.1f} cm and {da:.1f} deg from the pose of the "
            f"policy's {name!r} camera (tolerance {tol_p * 100:.0f} cm, {tol_a:.0f} deg); move the "
            f"camera to {list(want.pos)} looking at {list(want.target)}, or retrain with images "
            "from this pose"
        )
    return {"camera": name, "status": "ok", "position_m": dp, "angle_deg": da}


def make_robot(config: DeployConfig, embodiment: Embodiment, out_dir: Path, sim_env=None, kin=None):
    """The backend's Robot (sim: a SimRobot on `sim_env`; dry-run: a DryRunRobot starting at the
    sim world's posture or home; real: XArmRobot on the SDKs)."""
    b = config.backend
    if b is Backend.SIM:
        from videodex.deploy.sim_robot import SimRobot

        return SimRobot(sim_env, config.rate_hz, None if kin is None else kin.flange_ik)
    if b is Backend.DRY_RUN:
        from videodex.deploy.robots import DryRunRobot

        if sim_env is not None:
            q0 = sim_env.data.qpos[sim_env.arm_qadr].copy()
        else:
            q0 = kin.home_q
        return DryRunRobot(
            out_dir / "commands.jsonl",
            embodiment,
            q0,
            hand_open(embodiment),
            None if kin is None else kin.flange_ik,
        )
    from videodex.deploy.robots import XArmRobot
    from videodex.deploy.xarm import XArm, XArmGripper

    arm = XArm(config=config.xarm)
    if b is Backend.XARM_LEAP:
        from videodex.deploy.leap import LeapHand

        return XArmRobot(arm, LeapHand(config.leap))
    return XArmRobot(arm, XArmGripper(arm.api, config.xarm))


def _ask(prompt: str) -> bool:
    import typer

    return bool(typer.confirm(prompt, default=False))


def deploy(
    predictor: Predictor,
    config: DeployConfig,
    out_dir: str | Path,
    *,
    embodiment: Embodiment | str = Embodiment.LEAP,
    checkpoint: str = "",
    robot: Robot | None = None,
    ask: Callable[[str], bool] = _ask,
    say: Callable[[str], None] = log.info,
    guard: StopGuard | None = None,
) -> DeployResult:
    """Run one open-loop deployment (module docstring). `robot`: a ready Robot (tests pass
    drivers on fakes), else `make_robot`; `guard`: the signal / terminal guard (default: a
    `StopGuard` on every stop signal and the controlling terminal). Raises SafetyViolation /
    DriverError / DeployError / Interrupted / KeyboardInterrupt after stopping the robot; the
    run folder then holds the report."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    emb = config.backend.embodiment(Embodiment(embodiment))
    if config.backend.real and Embodiment(embodiment) is not emb:
        raise DeployError(
            f"the checkpoint is for {Embodiment(embodiment).value}, the backend "
            f"{config.backend.value} drives {emb.value}"
        )
    summary: dict[str, Any] = {
        "status": "started",
        "backend": config.backend.value,
        "embodiment": emb.value,
        "checkpoint": checkpoint,
        "config": config.to_dict(),
        "files": [],
    }
    guard = guard if guard is not None else StopGuard()
    rec = record.Recording(emb.hand_dim)
    plan = None
    sim_env = None
    with guard:
        try:
            kin = Kinematics(emb, config.limits)
            summary["camera_check"] = check_camera(config, predictor)
            spec = cam.parse_camera(
                config.camera, cam.CameraKind.DEVICE if config.backend.real else cam.CameraKind.SIM
            )
            if config.backend is Backend.SIM or spec.kind is cam.CameraKind.SIM:
                from videodex.deploy.sim_robot import make_sim_env

                sim_env = make_sim_env(config.task, emb, config.episode, config.seed, config.split)
            if robot is None:
                robot = make_robot(config, emb, out, sim_env, kin)
            robot.connect()
            state = robot.read()
            Watchdog(emb, config.limits).check_finite(0, state)
            start = np.concatenate([kin.wrist(state.arm_q), state.hand_q]).astype(np.float32)
            image = cam.capture(spec, sim_env, camera=policy_camera(predictor))
            say(f"first image {image.shape} from {spec.kind.value}; predicting")
            actions = np.asarray(predictor.predict_batch(image[None], start[None]), np.float64)
            if actions.shape != (1, N_STEPS, emb.action_dim):
                raise DeployError(
                    f"predictor returned {actions.shape}, expected (1, 200, {emb.action_dim})"
                )
            plan = make_plan(actions[0], kin, state.arm_q, config.duration, state.hand_q)
            schedule = make_schedule(plan, kin, config.rate_hz, config.settle, state.arm_q)
            say("plan passed every safety check; rendering the preview")
            from videodex.deploy import preview

            if config.plots:
                summary["files"] += [str(p) for p in preview.plot_plan(plan, out, config.limits)]
            summary["files"] += [
                str(p) for p in preview.render_plan(plan, emb, out, video=config.preview_video)
            ]
            if not config.confirm and not ask(
                f"execute on {config.backend.value}? (preview in {out})"
            ):
                summary["status"] = "declined"
                guard.stopping()
                robot.stop(relax=config.relax_on_stop)
                return _finish(out, summary, plan, rec, config.plots, robot)
            summary["status"] = "moving"
            replanner = None
            if not config.replan.open_loop(len(plan.actions)):
                from videodex.deploy.replan import Replanner

                def grab() -> np.ndarray:
                    return cam.capture(spec, sim_env, camera=policy_camera(predictor))

                replanner = Replanner(predictor, config.replan, kin, plan, schedule, grab,
                                      state.arm_q, state.hand_q, config.duration, config.rate_hz,
                                      config.settle)  # fmt: skip
            try:
                _execute(robot, schedule, kin, config, rec, summary, guard, replanner)
            finally:
                if replanner is not None:
                    plan = replanner.plan
                    summary["replans"] = {"policy_calls": replanner.calls, "log": replanner.log}
            guard.stopping()
            robot.stop(relax=config.relax_on_stop)
            summary["status"] = "done"
            summary["stop"] = stop_record(config, guard, len(rec), "the plan finished")
            if sim_env is not None and config.backend is Backend.SIM:
                summary["sim_success"] = bool(sim_env.success())
            return _finish(out, summary, plan, rec, config.plots, robot)
        except BaseException as exc:
            guard.stopping()  # from here on, signals are recorded, never raised
            if robot is not None:
                try:
                    robot.stop(relax=config.relax_on_stop)
                except Exception as stop_exc:  # report both; the original error is re-raised
                    log.error("stopping the robot failed: %s", stop_exc)
                    summary["stop_error"] = f"{type(stop_exc).__name__}: {stop_exc}"
            if summary["status"] == "moving":
                summary["status"] = "aborted"
            elif summary["status"] in ("done", "declined"):
                pass  # the motion (or the refusal to move) was over: the failure came after
            elif isinstance(exc, Interrupted | KeyboardInterrupt):
                summary["status"] = "interrupted"
            else:
                summary["status"] = "refused"
            summary["reason"] = f"{type(exc).__name__}: {exc}"
            summary["stop"] = stop_record(config, guard, len(rec), summary["reason"], exc)
            _finish(out, summary, plan, rec, config.plots, robot)
            raise
        finally:
            if robot is not None:
                robot.close()
            if sim_env is not None:
                sim_env.close()


def stop_record(config: Any, guard: StopGuard, ticks: int, cause: str, exc=None) -> dict[str, Any]:
    """What the report says about the stop: why, after how many ticks, the arm, the hand, the
    signals. config: any run config with `backend.real` and `relax_on_stop` (deploy, teleop)."""
    sig = getattr(exc, "signal", None)
    if isinstance(exc, KeyboardInterrupt):
        sig = "SIGINT"
    return {
        "cause": cause,
        "signal": sig,
        "after_ticks": ticks,
        "arm": "stop state" if config.backend.real else "held where it is",
        "hand": "relaxed" if config.relax_on_stop else "held at its last target",
        "signals_received": list(guard.received),
    }


def _execute(
    robot: Robot,
    schedule: Schedule,
    kin: Kinematics,
    config: DeployConfig,
    rec: record.Recording,
    summary: dict[str, Any],
    guard: StopGuard,
    replanner=None,
) -> None:
    realtime = config.backend.real or (config.backend is Backend.DRY_RUN and config.realtime)
    watchdog = Watchdog(kin.embodiment, config.limits, paced=realtime)
    rate = RateLimiter(config.rate_hz, sleep=time.sleep if realtime else (lambda _s: None))
    tick_limit = 1.0 / config.rate_hz + config.limits.max_loop_lateness_s
    n = schedule.n_ticks
    summary["ticks"] = n
    summary["rate_hz"] = config.rate_hz
    summary["duration_s"] = (schedule.n_move - 1) / config.rate_hz
    summary["arm_mode"] = config.arm_mode.value
    t0 = time.perf_counter()
    late = 0.0
    try:
        state = None
        for k in range(n):
            if realtime:
                guard.arm_timer(tick_limit, k)  # a tick that blocks is abandoned at the limit
            # a replan (image, prediction, checks) runs inside its tick's time limit
            update = None if replanner is None else replanner.at(k, state)
            if update is not None:  # checked whole before any of its commands is sent
                schedule = update[1]
            j = schedule.tick(k)
            arm, hand = schedule.arm[j], schedule.hand[j]
            with guard.io():  # a signal waits for the end of the tick's I/O
                if config.arm_mode is ArmMode.POSE:
                    robot.command_pose(schedule.flange_pos[j], schedule.flange_rot[j], hand)
                else:
                    robot.command(arm, hand)
                state = robot.read()
                rec.append(k / config.rate_hz, arm, hand, state, late)
                robot.check()
            guard.check()
            now = time.perf_counter() - t0 if realtime else k / config.rate_hz
            watchdog.check(k, state, arm, now)
            late = rate.sleep()
            watchdog.check_lateness(k, late)
    finally:
        guard.disarm_timer()
        wall = time.perf_counter() - t0
        summary["timing"] = {
            "wall_s": wall,
            "achieved_hz": len(rec) / max(wall, 1e-9),
            "max_lateness_s": rate.max_lateness,
            "overruns": rate.overruns,
            "realtime": realtime,
        }


def _finish(
    out: Path,
    summary: dict[str, Any],
    plan: JointPlan | None,
    rec,
    plots: bool = True,
    robot: Robot | None = None,
) -> DeployResult:
    if robot is not None and robot.notes:
        summary["notes"] = robot.notes
    if len(rec):
        summary["files"] += [str(p) for p in rec.save(out)]
        if plots:
            summary["files"].append(str(record.plot_tracking(rec, out / "tracking.png")))
        summary["tracking"] = rec.tracking_error()
    summary["recorded_ticks"] = len(rec)
    summary["files"].append(str(out / "summary.json"))
    record.write_report(out, summary)
    return DeployResult(summary["status"], out, plan, rec, summary)
