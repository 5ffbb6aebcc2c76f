"""The table-top world: the robot, a table, lights and cameras, tuned for CPU rendering.

Frames: MuJoCo's world frame is the robot base frame (x forward to the table, y left, z up). The
robot stands on a stand whose top is `TABLE_Z` below the table top, so the table-top work lies
inside the wrist workspace box of the retargeting pipeline (`videodex.geometry.workspace`,
z 0.15-0.45 m) — the wrist of a hand touching the table is about 0.1 m above it.

Cameras: the policy cameras of `videodex.robots.cameras` (`head`, the human-eye camera and the
default policy camera; `front`, the third-person camera across the table), 128 x 128 px by
default, and `overview`, a wider side view for rollout videos.

Rendering: no shadows, no reflections, no textures except a plain grid on the floor; one
directional light plus the headlight. Physics: 2 ms step, implicitfast integrator, elliptic-free
(pyramidal) cones, gravity -z.
"""

from __future__ import annotations

import mujoco

from videodex.data.trajectory import Embodiment
from videodex.robots.assembly import RobotNames, add_robot
from videodex.robots.cameras import (
    DEFAULT_CAMERA,
    POLICY_CAMERAS,
    TABLE_TOP_Z,
    CameraPose,
    PolicyCamera,
    camera_pose,
)

TABLE_Z = TABLE_TOP_Z  # m, table top in the robot base frame (one home: robots.cameras)
TABLE_X = (0.15, 0.95)  # m, table extent along x
TABLE_Y = (-0.55, 0.55)
TABLE_THICKNESS = 0.04
FLOOR_Z = TABLE_Z - 0.75
TIMESTEP = 0.002  # s
IMAGE_SIZE = 128  # px, the policy's first image
FRONT_CAMERA = PolicyCamera.FRONT.value
HEAD_CAMERA = PolicyCamera.HEAD.value
POLICY_CAMERA = DEFAULT_CAMERA.value  # the camera of the policy's first image by default
OVERVIEW_CAMERA = "overview"
TABLE_RGBA = (0.62, 0.52, 0.42, 1.0)


OVERVIEW = CameraPose(pos=(0.55, -1.05, 0.65), target=(0.4, 0.0, TABLE_Z + 0.1), fovy=55.0)
FRONT = POLICY_CAMERAS[PolicyCamera.FRONT]
HEAD = POLICY_CAMERAS[PolicyCamera.HEAD]


def camera_pose_name(camera: PolicyCamera | str) -> str:
    """The MuJoCo camera name of a policy camera; raises CameraError listing the valid ones."""
    camera_pose(camera)  # raises CameraError naming the valid cameras
    return PolicyCamera(camera).value


def scene_spec(embodiment: Embodiment | str) -> tuple[mujoco.MjSpec, RobotNames]:
    """A fresh MjSpec: options, visual settings, floor, table, lights, cameras and the robot."""
    spec = mujoco.MjSpec()
    spec.modelname = f"videodex_{Embodiment(embodiment).value}"
    spec.compiler.degree = False
    opt = spec.option
    opt.timestep = TIMESTEP
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    opt.gravity = [0.0, 0.0, -9.81]
    vis = spec.visual
    vis.quality.shadowsize = 0
    vis.quality.offsamples = 0
    vis.headlight.ambient = [0.35, 0.35, 0.35]
    vis.headlight.diffuse = [0.45, 0.45, 0.45]
    vis.headlight.specular = [0.0, 0.0, 0.0]
    vis.global_.offwidth = 640
    vis.global_.offheight = 480
    world = spec.worldbody
    world.add_light(
        name="sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        dir=[-0.3, 0.4, -1.0],
        diffuse=[0.55, 0.55, 0.55],
        specular=[0.0, 0.0, 0.0],
        castshadow=False,
    )
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3.0, 3.0, 0.1],
        pos=[0.0, 0.0, FLOOR_Z],
        rgba=[0.32, 0.34, 0.36, 1.0],
    )
    cx, cy = (TABLE_X[0] + TABLE_X[1]) / 2, (TABLE_Y[0] + TABLE_Y[1]) / 2
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[(TABLE_X[1] - TABLE_X[0]) / 2, (TABLE_Y[1] - TABLE_Y[0]) / 2, TABLE_THICKNESS / 2],
        pos=[cx, cy, TABLE_Z - TABLE_THICKNESS / 2],
        rgba=list(TABLE_RGBA),
        friction=[0.8, 0.005, 0.0001],
    )
    world.add_geom(
        name="stand",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.1, 0.1, (-FLOOR_Z) / 2],
        pos=[0.0, 0.0, FLOOR_Z / 2],
        rgba=[0.2, 0.2, 0.22, 1.0],
    )
    cams = [(c.value, pose) for c, pose in POLICY_CAMERAS.items()] + [(OVERVIEW_CAMERA, OVERVIEW)]
    for name, cam in cams:
        world.add_camera(name=name, pos=list(cam.pos), xyaxes=cam.xyaxes(), fovy=cam.fovy)
    names = add_robot(spec, embodiment)
    return spec, names
