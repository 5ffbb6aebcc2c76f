"""videodex.sim: the MuJoCo world where robot demonstrations are collected and policies scored.

Layout (each module small; data flows top to bottom):

    xarm.py, robot.py      the xArm6 (from FACTS.md kinematics) + LEAP Hand / gripper, wrist frame
    scene.py, render.py    table, lights, cameras (`front` = the policy's 128 px first image)
    ik.py, execute.py      damped-least-squares IK; open-loop execution of a Trajectory
    objects.py, tasks/     object variants, the task registry (one module per task family)
    experts/               keyframe motions and grasp poses of the scripted experts
    env.py                 one episode: build (cached), reset, first image, execute, success
    collect.py             expert demos -> TrajectoryStore (resumable, failures dropped)
    evaluate.py, report.py Predictor -> success rate (Wilson CI), per-object, videos, markdown
    show.py                a reset + expert rollout as PNG strip / mp4

Public entry points are re-exported lazily (importing `videodex.sim` stays cheap).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "SimEnv": "videodex.sim.env",
    "Rollout": "videodex.sim.env",
    "collect": "videodex.sim.collect",
    "CollectResult": "videodex.sim.collect",
    "evaluate": "videodex.sim.evaluate",
    "EvalResult": "videodex.sim.evaluate",
    "ExpertPredictor": "videodex.sim.evaluate",
    "run_episode": "videodex.sim.evaluate",
    "ExecConfig": "videodex.sim.execute",
    "Split": "videodex.sim.objects",
    "NOMINAL_WRIST": "videodex.robots.assembly",
    "get_task": "videodex.sim.tasks",
    "make_episode": "videodex.sim.tasks",
    "make_episodes": "videodex.sim.tasks",
    "registered": "videodex.sim.tasks",
    "SimError": "videodex.sim.tasks.base",
    "show": "videodex.sim.show",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'videodex.sim' has no attribute {name!r}")
