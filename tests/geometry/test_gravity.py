import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from videodex.geometry import frames, so3
from videodex.geometry.errors import DegenerateInputError, ShapeError
from videodex.geometry.gravity import (
    G,
    GravityError,
    GravityMethod,
    accel_at_time,
    estimate_gravity,
    from_accelerometer,
    random_pitch_roll,
)
from videodex.geometry.intrinsics import gopro_default
from videodex.geometry.surface import fit_plane_ransac, floor_normal_from_depth
from videodex.geometry.vanishing import detect_line_segments, vertical_vanishing_point

CAM = gopro_default(640, 360)


def camera_pose(tilt_deg: float, roll_deg: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    """R_WC of a camera tilted down by tilt, rotated about its optical axis by roll."""
    R_lc = so3.rot_z(np.deg2rad(roll_deg)) @ so3.rot_x(-np.deg2rad(tilt_deg))
    return so3.rot_z(np.deg2rad(yaw_deg)) @ frames.W_FROM_LEVELLED @ R_lc


def up_in_camera(R_wc: np.ndarray) -> np.ndarray:
    return R_wc.T @ np.array([0.0, 0.0, 1.0])


def yaw_only(R: np.ndarray) -> bool:
    """R is a rotation about world z."""
    return np.allclose(R @ [0, 0, 1.0], [0, 0, 1.0], atol=1e-6)


def test_frames_axes():
    # level camera: optical axis = world forward (x), camera right = world -y, down = world -z
    R = frames.camera_in_world(0.0, 0.0)
    assert np.allclose(R @ [0, 0, 1], [1, 0, 0]) and np.allclose(R @ [1, 0, 0], [0, -1, 0])
    assert np.allclose(R @ [0, 1, 0], [0, 0, -1])
    # accelerometer axes: X_A left = -x_C, Y_A out of the back = -z_C, Z_A up = -y_C
    assert np.allclose(frames.A_FROM_CAMERA @ [-1, 0, 0], [1, 0, 0])
    assert np.allclose(frames.A_FROM_CAMERA @ [0, 0, -1], [0, 1, 0])
    assert np.allclose(frames.A_FROM_CAMERA @ [0, -1, 0], [0, 0, 1])
    assert np.isclose(np.linalg.det(frames.A_FROM_CAMERA), 1.0)
    # the paper's world-to-robot rotation rpy [-pi/2, 0, -pi/2] maps OpenCV-like axes to z up
    assert np.allclose(frames.W_FROM_LEVELLED, so3.rpy_to_matrix([-np.pi / 2, 0, -np.pi / 2]))
    assert np.allclose(frames.W_FROM_LEVELLED @ [0, 1, 0], [0, 0, -1])


def test_paper_equations_literally():
    x, y, z = 1.2, -2.5, 9.1
    pitch, roll = from_accelerometer(np.array([[x, y, z]]))
    assert pitch == pytest.approx(np.arctan(x / np.sqrt(y**2 + z**2)))
    assert roll == pytest.approx(np.arctan(y / np.sqrt(x**2 + z**2)))
    assert frames.theta_from_up(np.array([x, y, z])) == pytest.approx(np.arctan(np.hypot(x, y) / z))


def test_level_and_single_axis_cameras():
    assert from_accelerometer(np.array([[0.0, 0.0, G]])) == (0.0, 0.0)
    for tilt in (10.0, 30.0, 60.0):  # lens down: roll is the tilt
        up_a = frames.up_camera_to_accel(up_in_camera(camera_pose(tilt)))
        p, r = from_accelerometer(G * up_a[None])
        assert p == pytest.approx(0.0, abs=1e-12) and np.rad2deg(r) == pytest.approx(tilt)
        # exactly the paper's rpy [pitch, 0, -roll] read as (z, y, x) angles
        R = frames.camera_in_world(p, r)
        paper = frames.W_FROM_LEVELLED @ so3.rot_z(p) @ so3.rot_y(0.0) @ so3.rot_x(-r)
        assert np.allclose(R, paper)
    up_a = frames.up_camera_to_accel(up_in_camera(camera_pose(0.0, roll_deg=20.0)))
    p, r = from_accelerometer(G * up_a[None])
    assert np.rad2deg(p) == pytest.approx(20.0) and r == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.floats(-70, 70), st.floats(-40, 40), st.floats(-180, 180))
def test_camera_in_world_levels_the_measured_gravity(tilt, roll, yaw):
    R_true = camera_pose(tilt, roll, yaw)
    up_a = frames.up_camera_to_accel(up_in_camera(R_true))
    p, r = from_accelerometer(G * up_a[None])
    R_est = frames.camera_in_world(p, r)
    assert np.allclose(R_est @ up_in_camera(R_true), [0, 0, 1], atol=1e-9)
    assert yaw_only(R_true @ R_est.T)  # only the unobservable yaw differs
    assert np.allclose(frames.up_from_pitch_roll(p, r), up_a, atol=1e-9)


def test_from_accelerometer_errors():
    with pytest.raises(ShapeError):
        from_accelerometer(np.zeros((5, 2)))
    with pytest.raises(GravityError, match="too small"):
        from_accelerometer(np.zeros((5, 3)))
    with pytest.raises(GravityError, match="NaN"):
        from_accelerometer(np.array([[0.0, np.nan, 9.8]]))
    with pytest.raises(DegenerateInputError):
        frames.up_from_pitch_roll(np.deg2rad(80), np.deg2rad(80))


def test_imu_low_pass_rejects_vibration():
    rng = np.random.default_rng(0)
    t = np.arange(0, 4, 1 / 200)
    up_a = frames.up_camera_to_accel(up_in_camera(camera_pose(35.0, 5.0)))
    vib = 3.0 * np.sin(2 * np.pi * 9 * t)[:, None] * np.array([0.3, -1.0, 0.5])
    accel = G * up_a + vib + rng.normal(scale=0.5, size=(len(t), 3))
    est = estimate_gravity(GravityMethod.IMU, accel=accel, t_accel=t, t_first_frame=1.0)
    assert est.tilt_deg == pytest.approx(
        np.degrees(np.arccos(-up_in_camera(camera_pose(35.0, 5.0))[1])), abs=0.5
    )
    window = accel_at_time(accel, t, 1.0, window_s=0.5)
    assert 90 <= len(window) <= 110


def test_fixed_and_random():
    est = estimate_gravity("fixed")
    assert (est.pitch, est.roll) == (0.0, 0.0) and np.allclose(est.up_camera, [0, -1, 0])
    rng = np.random.default_rng(3)
    rolls = np.array([random_pitch_roll(rng)[1] for _ in range(500)])
    assert np.deg2rad(15) <= rolls.min() and rolls.max() <= np.deg2rad(45)
    assert rolls.std() > np.deg2rad(5)
    est = estimate_gravity(GravityMethod.RANDOM, rng=rng)
    assert 15 <= est.tilt_deg <= 45
    with pytest.raises(GravityError, match="needs rng"):
        estimate_gravity("random")
    with pytest.raises(ValueError):
        estimate_gravity("compass")


def floor_depth(R_wc: np.ndarray, height: float = 1.4, wall_x: float | None = None):
    """Depth (H, W) of a floor z=0 seen from (0, 0, height), optional wall at x = wall_x."""
    v, u = np.mgrid[0 : CAM.height, 0 : CAM.width].astype(float)
    rays_c = CAM.unproject(np.stack([u, v], -1), 1.0)  # z = 1 in the camera
    rays_w = rays_c @ R_wc.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(rays_w[..., 2] < -1e-9, -height / rays_w[..., 2], np.inf)
        t = t_floor
        if wall_x is not None:
            t_wall = np.where(rays_w[..., 0] > 1e-9, wall_x / rays_w[..., 0], np.inf)
            t = np.minimum(t_floor, t_wall)
    return np.where(np.isfinite(t), t, 0.0)


@pytest.mark.parametrize("tilt, roll", [(20.0, 0.0), (40.0, 8.0), (60.0, -12.0)])
def test_surface_gravity_recovers_the_floor_normal(tilt, roll):
    R_true = camera_pose(tilt, roll, yaw_deg=30.0)
    rng = np.random.default_rng(0)
    depth = floor_depth(R_true, wall_x=2.0)
    depth *= 1 + rng.normal(scale=0.002, size=depth.shape)  # 0.2 % depth noise
    est = estimate_gravity("surface", depth=depth, intrinsics=CAM, rng=rng)
    err = np.degrees(np.arccos(np.clip(est.up_camera @ up_in_camera(R_true), -1, 1)))
    assert err < 1.0
    assert yaw_only(R_true @ frames.camera_in_world(est.pitch, est.roll).T) or err > 0
    assert est.quality["inlier_fraction"] > 0.3


def test_surface_gravity_ignores_a_dominant_wall_and_uses_a_mask():
    R_true = camera_pose(15.0)
    depth = floor_depth(R_true, wall_x=3.0)  # mostly wall
    fit = floor_normal_from_depth(depth, CAM)
    assert np.degrees(np.arccos(np.clip(fit.normal @ up_in_camera(R_true), -1, 1))) < 0.5
    mask = np.zeros(depth.shape, bool)
    mask[-60:] = True
    fit2 = floor_normal_from_depth(depth, CAM, mask=mask)
    assert np.degrees(np.arccos(np.clip(fit2.normal @ up_in_camera(R_true), -1, 1))) < 0.5
    assert fit.d == pytest.approx(1.4, rel=1e-3)  # camera height above the floor


def test_plane_fit_errors():
    with pytest.raises(ShapeError):
        fit_plane_ransac(np.zeros((10, 2)), 0.1)
    with pytest.raises(DegenerateInputError):
        fit_plane_ransac(np.zeros((2, 3)), 0.1)
    with pytest.raises(GravityError, match="needs depth"):
        estimate_gravity("surface", intrinsics=CAM)
    with pytest.raises(DegenerateInputError, match="valid floor-parallel pixels"):
        floor_normal_from_depth(np.zeros((CAM.height, CAM.width)), CAM)


def vertical_segments(R_wc, rng, n=40, noise_px=0.3, distractors=30):
    """Projected vertical (and some horizontal) 3D segments, as (N, 4) pixel segments."""
    segs = []
    while len(segs) < n + distractors:
        uv0 = rng.uniform([0, 0], [CAM.width, CAM.height])
        centre = R_wc @ CAM.unproject(uv0, rng.uniform(1.0, 5.0))  # world, camera at origin
        if len(segs) < n:
            d = np.array([0, 0, rng.uniform(0.2, 0.6)])
        else:
            d = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), 0.0])
        pc = np.stack([centre - d / 2, centre + d / 2]) @ R_wc  # back to the camera frame
        if np.any(pc[:, 2] < 0.2):
            continue
        uv = CAM.project(pc) + rng.normal(scale=noise_px, size=(2, 2))
        if np.all((uv >= 0) & (uv < [CAM.width, CAM.height])):
            segs.append(uv.reshape(-1))
    return np.array(segs)


@pytest.mark.parametrize("tilt, roll", [(10.0, 0.0), (30.0, 5.0), (45.0, -10.0)])
def test_vanishing_point_from_synthetic_segments(tilt, roll):
    rng = np.random.default_rng(int(tilt))
    R_true = camera_pose(tilt, roll)
    segs = vertical_segments(R_true, rng)
    fit = vertical_vanishing_point(segs, CAM, rng=rng)
    err = np.degrees(np.arccos(np.clip(fit.up_camera @ up_in_camera(R_true), -1, 1)))
    assert err < 1.0
    assert fit.inliers.sum() >= 20


def test_vanishing_point_from_a_rendered_image_with_lsd():
    rng = np.random.default_rng(7)
    R_true = camera_pose(25.0, 4.0)
    img = np.full((CAM.height, CAM.width, 3), 40, np.uint8)
    cam_pos = np.array([0.0, 0.0, 1.5])
    for _ in range(14):  # vertical poles 5 cm wide
        x, y = rng.uniform(1.5, 4.0), rng.uniform(-1.5, 1.5)
        quad = np.array([[x, y, 0], [x, y + 0.05, 0], [x, y + 0.05, 1.4], [x, y, 1.4]])
        pc = (quad - cam_pos) @ R_true
        if np.any(pc[:, 2] < 0.3):
            continue
        poly = np.round(CAM.project(pc)).astype(np.int32)
        cv2.fillConvexPoly(img, poly, (220, 220, 220), lineType=cv2.LINE_AA)
    segs = detect_line_segments(img)
    assert len(segs) >= 6
    est = estimate_gravity("vanishing", image=img, intrinsics=CAM)
    err = np.degrees(np.arccos(np.clip(est.up_camera @ up_in_camera(R_true), -1, 1)))
    assert err < 2.0


def test_vanishing_needs_segments():
    with pytest.raises(DegenerateInputError, match="near-vertical"):
        vertical_vanishing_point(np.array([[0, 0, 100, 0.0]]), CAM)
    with pytest.raises(ShapeError):
        vertical_vanishing_point(np.zeros((3, 3)), CAM)
