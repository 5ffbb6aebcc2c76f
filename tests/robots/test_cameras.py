"""The policy cameras: poses, the human-eye camera's geometry, extrinsics files, the sim render."""

import numpy as np
import pytest

from videodex.robots.cameras import (
    FRONT,
    GOPRO_CROP_FOVY,
    HEAD,
    POLICY_CAMERAS,
    CameraError,
    CameraPose,
    PolicyCamera,
    camera_pose,
    load_extrinsics,
    resolve_camera,
    write_extrinsics,
)


def _pixel(cam: CameraPose, p_base: np.ndarray) -> np.ndarray:
    """Normalised image coordinates (x, y in [-1, 1] inside a square image) and depth."""
    p = cam.rotation().T @ (np.asarray(p_base, float) - np.asarray(cam.pos))
    f = 1.0 / np.tan(np.radians(cam.fovy) / 2)
    return np.array([f * p[0] / p[2], f * p[1] / p[2], p[2]])


@pytest.mark.parametrize("cam", list(POLICY_CAMERAS.values()))
def test_camera_axes_are_a_rotation_looking_at_the_target(cam):
    R = cam.rotation()
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    fwd = np.subtract(cam.target, cam.pos)
    assert np.allclose(R[:, 2], fwd / np.linalg.norm(fwd))
    assert R[2, 1] < 0  # image down points down in the world
    x, y = np.array(cam.xyaxes()[:3]), np.array(cam.xyaxes()[3:])
    assert np.allclose(x, R[:, 0]) and np.allclose(y, -R[:, 1])  # MuJoCo: y up, looks along -z


def test_head_camera_is_a_human_eye():
    assert 15.0 <= HEAD.pitch_deg <= 45.0
    assert np.isclose(HEAD.fovy, GOPRO_CROP_FOVY) and 26 < GOPRO_CROP_FOVY < 27
    assert HEAD.pos[0] < 0 and 0.52 <= HEAD.pos[2] - 0.12 <= 0.80  # behind, eye above table


@pytest.mark.parametrize("embodiment", ["leap", "gripper"])
def test_the_head_camera_sees_the_objects_and_not_the_hand_at_home(embodiment):
    from videodex.robots.assembly import home_wrist
    from videodex.sim.tasks.pick import PICK_REGIONS

    home = home_wrist(embodiment)[:3]
    # the wrist and the palm are out of the image; the fingertips, up to 17 cm ahead, may show
    # at its right border, far from every place an object can start
    for dx in (0.0, 0.08):
        u = _pixel(HEAD, home + np.array([dx, 0.0, 0.0]))
        assert u[2] > 0 and max(abs(u[0]), abs(u[1])) > 1.0, (dx, u)
    tips = [_pixel(HEAD, home + np.array([0.17, dy, -0.03]))[:2] for dy in (-0.05, 0.05)]
    for region in PICK_REGIONS.values():
        for x in region.x:
            for y in region.y:
                u = _pixel(HEAD, [x, y, 0.14])
                assert max(abs(u[0]), abs(u[1])) < 0.95, (x, y, u)  # inside, with a margin
                assert min(np.linalg.norm(u[:2] - t) for t in tips) > 0.3, (x, y, u, tips)


def test_extrinsics_round_trip_and_errors(tmp_path):
    path = write_extrinsics(tmp_path / "cam.json", HEAD)
    back = load_extrinsics(path)
    dp, da = back.distance_to(HEAD)
    assert dp < 1e-9 and da < 1e-4
    assert resolve_camera(path) == back and resolve_camera("front") == FRONT
    (tmp_path / "matrix.json").write_text(
        '{"T_base_cam": ' + str(HEAD.T_base_cam().tolist()) + ', "fovy": 30}'
    )
    m = load_extrinsics(tmp_path / "matrix.json")
    assert m.distance_to(HEAD)[1] < 1e-4 and m.fovy == 30
    (tmp_path / "bad.json").write_text('{"pos": [0, 0, 1]}')
    with pytest.raises(CameraError, match=r"bad\.json"):
        load_extrinsics(tmp_path / "bad.json")
    with pytest.raises(CameraError, match="head, front"):
        camera_pose("side")
    with pytest.raises(CameraError, match="straight"):
        CameraPose((0, 0, 1), (0, 0, 0))
    assert PolicyCamera("head") is PolicyCamera.HEAD


def test_the_sim_renders_every_policy_camera():
    from videodex.sim.env import SimEnv
    from videodex.sim.tasks import make_episodes

    ep = make_episodes("pick", "test", "leap", 1, 0)[0]
    env = SimEnv(ep.task, ep.variant, ep.embodiment)
    try:
        env.reset(ep)
        imgs = {c.value: env.first_image(32, c.value) for c in PolicyCamera}
    finally:
        env.close()
    assert all(im.shape == (32, 32, 3) and im.dtype == np.uint8 for im in imgs.values())
    assert not np.array_equal(imgs["head"], imgs["front"])
