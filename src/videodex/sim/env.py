"""One simulated episode end to end: build (cached), reset from a seeded Episode, render the first
image, execute a trajectory open-loop, read success.

    env = SimEnv(Task.PICK, "mug", Embodiment.LEAP)
    start = env.reset(episode)             # (6 + H,) initial wrist + hand state
    image = env.first_image()              # (128, 128, 3) uint8 from the `front` camera
    rollout = env.execute(actions)         # actions (T, 6 + H) -> Rollout(success, ...)

Compiled models are cached per process by (task, variant, embodiment); an MjData is per env.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import mujoco
import numpy as np
from threadpoolctl import threadpool_limits

from videodex.data.trajectory import Embodiment, Task
from videodex.robots import joint_plan
from videodex.robots.assembly import HOME_SEED, RobotNames, hand_open, set_hand_state
from videodex.robots.cameras import PolicyCamera
from videodex.robots.ik import ArmIK, wrist_to_pose
from videodex.sim import execute
from videodex.sim.render import Cameras
from videodex.sim.scene import IMAGE_SIZE, POLICY_CAMERA, scene_spec
from videodex.sim.tasks import get_task
from videodex.sim.tasks.base import Episode, SimError

RESET_SETTLE = 0.3  # s of physics after a reset, so objects (and cloth) come to rest


@functools.cache
def one_blas_thread() -> None:
    """Keep this process's BLAS (numpy's OpenBLAS) to one thread, once per process.

    A simulating process's linear algebra is small (6 x 6 IK); with the default thread count the
    spare OpenBLAS threads spin beside the physics: on 2 cores the pick scene stepped at the same
    rate but burned twice the CPU time, and 2 evaluation workers ran slower than 1. torch's own
    thread pool is not touched.
    """
    threadpool_limits(1, user_api="blas")


@functools.lru_cache(maxsize=64)
def build_model(
    task: Task, variant: str, embodiment: Embodiment
) -> tuple[mujoco.MjModel, RobotNames]:
    """Compile the scene of `task` with object `variant` and the robot `embodiment` (cached)."""
    impl = get_task(task)
    spec, names = scene_spec(embodiment)
    impl.build(spec, impl.variant(variant), embodiment)
    return spec.compile(), names


@dataclasses.dataclass
class Rollout:
    """Outcome of one executed trajectory. metrics: the task's measurements; warnings: MuJoCo
    warning counters that fired; frames: recorded (H, W, 3) images when asked for."""

    success: bool
    metrics: dict[str, float]
    max_ik_pos_err: float
    n_clamped: int
    physics_steps: int
    warnings: dict[str, int]
    frames: list[np.ndarray] = dataclasses.field(default_factory=list)


class SimEnv:
    """A task world with one object variant for one embodiment (not thread-safe)."""

    def __init__(self, task: Task | str, variant: str, embodiment: Embodiment | str) -> None:
        one_blas_thread()
        self.task = Task(task)
        self.embodiment = Embodiment(embodiment)
        self.impl = get_task(self.task)
        self.variant = self.impl.variant(variant)
        self.model, self.names = build_model(self.task, variant, self.embodiment)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.arm_act = np.array([m.actuator(a).id for a in self.names.arm_actuators])
        self.hand_act = np.array([m.actuator(a).id for a in self.names.hand_actuators])
        self.arm_qadr = np.array([m.joint(j).qposadr[0] for j in self.names.arm_joints])
        self.ik = ArmIK(m, self.names.arm_joints, self.names.wrist_site)
        home_q = self.ik.solve(
            *wrist_to_pose(self.impl.home(self.embodiment)), HOME_SEED[self.embodiment]
        ).q
        self.ik.rest = home_q
        self.home_q = home_q
        self._cameras: Cameras | None = None
        self.episode: Episode | None = None
        self.start: np.ndarray | None = None

    @property
    def cameras(self) -> Cameras:
        if self._cameras is None:
            self._cameras = Cameras(self.model)
        return self._cameras

    def reset(self, episode: Episode) -> np.ndarray:
        """Put the world in `episode`'s initial state; returns the start state (6 + H,) float32."""
        if episode.task is not self.task or episode.embodiment is not self.embodiment:
            raise SimError(
                f"episode {episode.episode_id} is for {episode.task.value}/"
                f"{episode.embodiment.value}, this env is {self.task.value}/{self.embodiment.value}"
            )
        if episode.variant != self.variant.name:
            raise SimError(f"episode {episode.episode_id}: variant {episode.variant!r} != env's")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        wrist = np.asarray(episode.state["start_wrist"], float)
        q = self.ik.solve(*wrist_to_pose(wrist), self.home_q).q
        d.qpos[self.arm_qadr] = q
        d.ctrl[self.arm_act] = q
        hand = hand_open(self.embodiment)
        set_hand_state(m, d, self.names, hand)
        self.impl.reset(m, d, episode.state, self.embodiment)
        mujoco.mj_forward(m, d)
        for _ in range(round(RESET_SETTLE / m.opt.timestep)):
            mujoco.mj_step(m, d)
        d.time = 0.0
        self.episode = episode
        self.start = np.concatenate([wrist, hand]).astype(np.float32)
        return self.start.copy()

    def first_image(self, size: int = IMAGE_SIZE, camera: str = POLICY_CAMERA) -> np.ndarray:
        """(size, size, 3) uint8 RGB from a policy camera (`videodex.robots.cameras`)."""
        return self.cameras.render(self.data, PolicyCamera(camera).value, size)

    def success(self) -> bool:
        self._need_reset()
        return bool(self.impl.success(self.model, self.data, self.episode.state))

    def metrics(self) -> dict[str, float]:
        self._need_reset()
        return {
            k: float(v)
            for k, v in self.impl.metrics(self.model, self.data, self.episode.state).items()
        }

    def _need_reset(self) -> None:
        if self.episode is None:
            raise SimError("call reset(episode) first")

    def execute(
        self,
        actions: np.ndarray,
        config: execute.ExecConfig = execute.ExecConfig(),
        record: tuple[str, int, int] | None = None,
        on_frame: Callable[[np.ndarray], None] | None = None,
    ) -> Rollout:
        """Run `actions` (T, 6 + H) open-loop from the current state (see `execute`).

        record: (camera, height, width) to render a frame every `config.frame_every` s; frames
        go to `on_frame` if given, else into `Rollout.frames`.
        """
        self._need_reset()
        m, d = self.model, self.data
        p = joint_plan.plan(self.ik, actions, self.embodiment, d.qpos[self.arm_qadr].copy())
        targets = np.concatenate([p.arm, p.hand], axis=1)
        acts = np.concatenate([self.arm_act, self.hand_act])
        frames: list[np.ndarray] = []
        cb = None
        if record is not None:
            cam, height, width = record
            sink = on_frame or frames.append

            def cb(_t: float) -> None:
                sink(self.cameras.render(d, cam, height, width))

        duration = config.duration or self.impl.duration
        settle = self.impl.settle if config.settle is None else config.settle
        execute.clear_warnings(d)
        n = execute.run(m, d, acts, targets, duration, settle, cb, config.frame_every)
        warnings = execute.fired_warnings(d)  # before the task's success and metrics read `d`
        return Rollout(
            success=self.success(),
            metrics=self.metrics(),
            max_ik_pos_err=float(np.max(p.ik_pos_err)),
            n_clamped=p.n_clamped,
            physics_steps=n,
            warnings=warnings,
            frames=frames,
        )

    def close(self) -> None:
        if self._cameras is not None:
            self._cameras.close()
            self._cameras = None
