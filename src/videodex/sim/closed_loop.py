"""Closed-loop evaluation of any Predictor: replanning every K rows, optionally perturbed.

    res = evaluate_closed_loop(predictor, "pick", "test", 50, replan=ReplanConfig(every=20),
                               perturb=PerturbConfig("shift"))

`videodex.sim.evaluate.evaluate` predicts once for all episodes, then executes them in worker
processes. Here the predictor is in the loop, so the episodes run in lockstep in this process,
segment by segment:

1. reset every seeded episode (the same episodes as `evaluate` with the same seed) and render its
   first image;
2. for each replan row k = 0, K, 2K, ... (< T - 1): render every episode's current image from the
   policy camera (k = 0: the first image), read its current wrist (FK of the measured arm) and
   hand (measured joints; gripper: the opening of its fingers), make one
   `predict_batch(images, states)` call over all episodes, and splice each new plan into the one
   being executed (`videodex.policy.replan`: rows <= k kept, a cross-fade into the aligned plan);
3. each episode then runs its physics up to the next replan row: IK for the newly needed rows,
   warm-started from the last committed row's joints (a path is solved row by row, so this is
   the open loop's IK cut into pieces), and the controls of `videodex.sim.execute.run` (the T
   rows spread over the task's duration, linear between rows, then held for `settle` s);
4. a perturbation (`videodex.sim.perturb`) is applied at its physics step, whatever the row.

With K >= T (one prediction) and no perturbation this is exactly `evaluate`: the same first
images, IK, controls and physics, bit for bit (tests/sim/test_closed_loop.py). The result is an
`EvalResult` with the replanning settings, the policy calls and the perturbation of every
episode added (`ClosedLoopResult`).

This module never imports a policy: a predictor is anything with `predict_batch`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from videodex.data.predictor import Predictor
from videodex.data.trajectory import WRIST_DIM, Embodiment, Task
from videodex.policy.replan import ReplanConfig, plan_velocity, predict, splice, takes_velocities
from videodex.robots.assembly import GRIPPER_MAX_GAP
from videodex.robots.cameras import PolicyCamera
from videodex.robots.ik import pose_to_wrist, wrist_to_pose
from videodex.robots.joint_plan import clamp_actions
from videodex.sim import perturb as pt
from videodex.sim.evaluate import (
    EVAL_SEED,
    VIDEO_SIZE,
    EpisodeOutcome,
    EvalResult,
    episode_rates,
    run_config,
)
from videodex.sim.execute import ExecConfig, clear_warnings, fired_warnings
from videodex.sim.objects import Split
from videodex.sim.scene import IMAGE_SIZE, OVERVIEW_CAMERA, POLICY_CAMERA, camera_pose_name
from videodex.sim.tasks import get_task, make_episodes
from videodex.sim.tasks.base import Episode, SimError


def measured_state(env) -> np.ndarray:
    """(6 + H,) float32 current wrist (FK of the measured arm joints, trajectory units) and hand
    (LEAP: the 16 measured joints, rad; gripper: the measured opening in [0, 1]) of a SimEnv."""
    d = env.data
    pos, rot = env.ik.forward(d.qpos[env.arm_qadr].copy())
    wrist = pose_to_wrist(pos, rot)
    m = env.model
    q = d.qpos[[m.joint(j).qposadr[0] for j in env.names.hand_joints]]
    if env.embodiment is Embodiment.LEAP:
        hand = np.asarray(q, float)
    else:
        hand = np.clip([float(np.mean(q)) / (GRIPPER_MAX_GAP / 2)], 0.0, 1.0)
    return np.concatenate([wrist, hand]).astype(np.float32)


class _Live:
    """One episode of the lockstep: its env, the plan being executed (T, D) in trajectory units,
    the joint targets of the rows solved so far (T, 6 + H), and where its physics is."""

    def __init__(self, env, cams, episode: Episode, config: ExecConfig) -> None:
        self.env, self.cams, self.episode = env, cams, episode
        self.start = env.reset(episode)
        m = env.model
        dt = m.opt.timestep
        impl = env.impl
        duration = config.duration or impl.duration
        settle = impl.settle if config.settle is None else config.settle
        self.n_move = max(2, round(duration / dt))
        self.n_total = self.n_move + round(settle / dt)
        self.every_frame = max(1, round(config.frame_every / dt))
        self.acts = np.concatenate([env.arm_act, env.hand_act])
        self.q_start = env.data.qpos[env.arm_qadr].copy()
        self.actions: np.ndarray | None = None
        self.targets: np.ndarray | None = None
        self.ik_pos_err: np.ndarray | None = None
        self.solved = 0
        self.n_clamped = 0
        self.p = 0
        self.calls = 0
        self.seconds = 0.0
        self.cpu = 0.0
        self.event: pt.PerturbEvent | None = None
        self.writer = None
        self.video: str | None = None
        clear_warnings(env.data)

    def set_plan(self, plan: np.ndarray, k: int, replan: ReplanConfig) -> None:
        if self.actions is None:
            t = len(plan)
            self.actions = np.asarray(plan, np.float64)
            self.targets = np.zeros((t, len(self.acts)))
            self.ik_pos_err = np.zeros(t)
            tg = np.linspace(0.0, t - 1, self.n_move)  # as `execute.control_schedule`
            self.row_of_step = tg
            self.i = np.minimum(np.floor(tg).astype(np.int64), t - 2)
            self.f = (tg - self.i)[:, None]
        else:
            self.actions = splice(self.actions, plan, k, replan)
        self.calls += 1

    def solve(self, last: int) -> None:
        """IK and hand targets for rows solved .. last (inclusive), from the committed row."""
        a = self.solved
        if last < a:
            return
        lo = max(a - 1, 0)
        clamped, _ = clamp_actions(self.actions[lo : last + 1], self.env.embodiment)
        new = clamped[a - lo :]
        self.n_clamped += int(np.count_nonzero(new != self.actions[a : last + 1]))
        pos, rot = wrist_to_pose(new[:, :WRIST_DIM])
        q0 = self.q_start if a == 0 else self.targets[a - 1, :6]
        res = self.env.ik.solve_path(pos, rot, q0)
        self.targets[a : last + 1] = np.concatenate([res.q, new[:, WRIST_DIM:]], axis=1)
        self.ik_pos_err[a : last + 1] = res.pos_err
        self.solved = last + 1

    def first_step_at(self, row: int) -> int:
        """The first physics step whose control lies at or past plan row `row`."""
        return int(np.searchsorted(self.row_of_step, row, side="left"))

    def advance(self, p_end: int) -> None:
        """Step the physics up to (not including) step p_end (module docstring, step 3)."""
        m, d = self.env.model, self.env.data
        p0 = self.p
        if p_end <= p0:
            return
        j = np.minimum(np.arange(p0, p_end), self.n_move - 1)
        i, f = self.i[j], self.f[j]
        ctrl = self.targets[i] * (1 - f) + self.targets[i + 1] * f
        ev = self.event
        for n, p in enumerate(range(p0, p_end)):
            if ev is not None and ev.applied is None and p == ev.step:
                ev.apply(self.env)
            d.ctrl[self.acts] = ctrl[n]
            mujoco.mj_step(m, d)
            if self.writer is not None and (p + 1) % self.every_frame == 0:
                self.writer.write(self.cams.render(d, OVERVIEW_CAMERA, *VIDEO_SIZE))
        self.p = p_end

    def outcome(self) -> EpisodeOutcome:
        env, ep = self.env, self.episode
        warnings = fired_warnings(env.data)  # before the task's success and metrics read it
        return EpisodeOutcome(
            episode_id=ep.episode_id,
            index=ep.index,
            variant=ep.variant,
            success=env.success(),
            metrics=env.metrics(),
            max_ik_pos_err=float(np.max(self.ik_pos_err)),
            n_clamped=self.n_clamped,
            physics_steps=self.p,
            warnings=warnings,
            seconds=self.seconds,
            video=self.video,
            cpu_seconds=self.cpu,
        )


@dataclasses.dataclass
class ClosedLoopResult(EvalResult):
    """An EvalResult plus `closed_loop` (replanning and perturbation settings, policy calls) and
    `episodes` (per episode: policy calls, the perturbation drawn and applied)."""

    closed_loop: dict[str, Any] = dataclasses.field(default_factory=dict)
    episodes: list[dict[str, Any]] = dataclasses.field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {**super().to_dict(), "closed_loop": self.closed_loop, "episodes": self.episodes}

    def write(self, out_dir: str | Path) -> Path:
        report = super().write(out_dir)
        c, t = self.closed_loop, self.timing
        pert = c.get("perturbation")
        text = (
            report.read_text().rstrip("\n")
            + "\n\n## Closed loop\n\n"
            + "\n".join(
                [
                    f"- replanning: every {c['replan']['every']} rows, {c['replan']['alignment']} "
                    f"alignment, {c['replan']['blend']}-row cross-fade",
                    f"- perturbation: {pert if pert else 'none'}",
                    f"- policy calls per episode {t['policy_calls_per_episode']:.1f}; "
                    f"{t['seconds_per_episode']:.2f} s per episode in lockstep "
                    f"(predict {t['predict_s_per_episode']:.3f} s, replan renders "
                    f"{t['render_s_per_episode']:.3f} s)",
                ]
            )
        )
        report.write_text(text + "\n")
        return report


def evaluate_closed_loop(
    predictor: Predictor,
    task: Task | str,
    split: Split | str = Split.TEST,
    episodes: int = 50,
    seed: int = EVAL_SEED,
    *,
    replan: ReplanConfig = ReplanConfig(),
    perturb: pt.PerturbConfig | None = None,
    embodiment: Embodiment | str = Embodiment.LEAP,
    out_dir: str | Path | None = None,
    videos: int = 0,
    config: ExecConfig = ExecConfig(),
    image_size: int = IMAGE_SIZE,
    name: str | None = None,
    progress: Callable[[str], None] | None = None,
    camera: str = POLICY_CAMERA,
    start: int = 0,
) -> ClosedLoopResult:
    """Score `predictor` on `episodes` seeded episodes with replanning every `replan.every` rows
    and an optional perturbation (module docstring). Same arguments as `evaluate` (one process:
    no workers or engine), plus `replan` and `perturb`; with `out_dir` it writes results.json,
    report.md and `videos` rollout mp4s there. start: the first episode index (default 0, as
    `evaluate`)."""
    from videodex.sim.env import SimEnv
    from videodex.sim.render import Cameras

    impl = get_task(task)
    split, emb = Split(split), Embodiment(embodiment)
    if episodes < 1:
        raise SimError(f"episodes must be >= 1, got {episodes}")
    say = progress or (lambda _msg: None)
    camera = camera_pose_name(camera)
    cam = PolicyCamera(camera).value
    t0 = time.perf_counter()
    eps = make_episodes(impl.task, split, emb, episodes, seed, start=start)
    cams: dict = {}
    live: list[_Live] = []
    vdir = None if out_dir is None else Path(out_dir) / "videos"
    timing = {"predict_s": 0.0, "render_s": 0.0, "execute_s": 0.0}
    try:
        images = []
        for n, ep in enumerate(eps):
            key = (ep.task, ep.variant, ep.embodiment)
            c0, w0 = time.process_time(), time.perf_counter()
            env = SimEnv(*key)
            lv = _Live(env, cams.get(key) or cams.setdefault(key, Cameras(env.model)), ep, config)
            if perturb is not None:
                lv.event = pt.draw(ep, perturb, lv.env.model.opt.timestep)
            images.append(lv.cams.render(lv.env.data, cam, image_size))
            if vdir is not None and n < videos:
                from videodex.video.encode import VideoWriter

                lv.video = str(vdir / f"{ep.episode_id}.mp4")
                lv.writer = VideoWriter(lv.video, fps=round(1.0 / config.frame_every))
                lv.writer.write(lv.cams.render(lv.env.data, OVERVIEW_CAMERA, *VIDEO_SIZE))
            lv.seconds += time.perf_counter() - w0
            lv.cpu += time.process_time() - c0
            live.append(lv)
        states = np.stack([lv.start for lv in live]).astype(np.float32)
        t1 = time.perf_counter()
        timing["reset_render_s"] = t1 - t0
        say(f"reset {len(eps)} episodes, rendered first images ({t1 - t0:.1f} s)")
        rows: list[int] | None = None
        s = 0
        while True:
            k = 0 if rows is None else rows[s]
            if rows is not None:  # a replan: the current images and states
                images, st = [], []
                for lv in live:
                    c0, w0 = time.process_time(), time.perf_counter()
                    images.append(lv.cams.render(lv.env.data, cam, image_size))
                    st.append(measured_state(lv.env))
                    dt = time.perf_counter() - w0
                    timing["render_s"] += dt
                    lv.seconds += dt
                    lv.cpu += time.process_time() - c0
                states = np.stack(st)
            vel = None if k == 0 else np.stack([plan_velocity(lv.actions, k) for lv in live])
            w0, c0 = time.perf_counter(), time.process_time()
            plans = np.asarray(predict(predictor, np.stack(images), states, vel), np.float64)
            dt, dc = time.perf_counter() - w0, time.process_time() - c0
            timing["predict_s"] += dt
            _check_plans(plans, len(eps), emb, None if rows is None else live[0].actions.shape)
            if rows is None:
                rows = replan.rows(plans.shape[1])
            for lv, plan in zip(live, plans, strict=True):
                lv.seconds += dt / len(live)
                lv.cpu += dc / len(live)
                w0, c0 = time.perf_counter(), time.process_time()
                lv.set_plan(plan, k, replan)
                last_seg = s + 1 >= len(rows)
                lv.solve(len(plan) - 1 if last_seg else rows[s + 1])
                lv.advance(lv.n_total if last_seg else lv.first_step_at(rows[s + 1]))
                dt_e = time.perf_counter() - w0
                timing["execute_s"] += dt_e
                lv.seconds += dt_e
                lv.cpu += time.process_time() - c0
            say(f"row {k}: predicted {len(eps)} plans, executed to the next replan")
            s += 1
            if s >= len(rows):
                break
        outcomes = [lv.outcome() for lv in live]
        for lv in live:
            if lv.writer is not None:
                lv.writer.close()
                lv.writer = None
    finally:
        for lv in live:
            if lv.writer is not None:
                lv.writer.abort()
            lv.env.close()
        for c in cams.values():
            c.close()
    t3 = time.perf_counter()
    n = len(eps)
    calls = sum(lv.calls for lv in live)
    per_core = sum(o.seconds for o in outcomes)
    per_cpu = sum(o.cpu_seconds for o in outcomes)
    timing.update(
        {
            **episode_rates(outcomes, t3 - t0, 1),
            "policy_calls": calls,
            "policy_calls_per_episode": calls / n,
            "predict_s_per_episode": timing["predict_s"] / n,
            "render_s_per_episode": timing["render_s"] / n,
            "seconds_per_episode": per_core / n,
            "cpu_seconds_per_episode": per_cpu / n,
        }
    )
    result = ClosedLoopResult(
        task=impl.task,
        split=split,
        embodiment=emb,
        seed=seed,
        predictor=name or type(predictor).__name__,
        outcomes=outcomes,
        timing=timing,
        config=run_config(impl, config, image_size, camera, "lockstep"),
        closed_loop={
            "replan": replan.to_dict(),
            "perturbation": None if perturb is None else perturb.to_dict(),
            "velocity_to_predictor": takes_velocities(predictor),
        },
        episodes=[
            {
                "episode_id": lv.episode.episode_id,
                "policy_calls": lv.calls,
                "perturbation": None if lv.event is None else lv.event.to_dict(),
            }
            for lv in live
        ],
    )
    if out_dir is not None:
        result.write(out_dir)
    return result


def _check_plans(plans: np.ndarray, n: int, emb: Embodiment, shape) -> None:
    if plans.ndim != 3 or plans.shape[0] != n or plans.shape[2] != emb.action_dim:
        raise SimError(f"predictor returned {plans.shape}, expected ({n}, T, {emb.action_dim})")
    if plans.shape[1] < 2 or (shape is not None and plans.shape[1:] != tuple(shape)):
        raise SimError(f"predictor returned {plans.shape}; plans must keep T >= 2 rows")
    if not np.all(np.isfinite(plans)):
        raise SimError("predictor returned NaN or inf actions")


def closed_loop_options(
    every: int, alignment: str, blend: int, perturb: str, at: float
) -> tuple[ReplanConfig | None, pt.PerturbConfig | None]:
    """Command-line values -> (replanning or None for the open loop, perturbation or None for
    "none"); raises SimError naming the bad value."""
    try:
        replan = ReplanConfig(every=every, blend=blend, alignment=alignment)
        pert = None if perturb == "none" else pt.PerturbConfig(kind=perturb, at=at)
    except ValueError as e:
        raise SimError(str(e)) from None
    return (None if replan.open_loop() else replan), pert
