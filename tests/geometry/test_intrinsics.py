import numpy as np
import pytest

from videodex.geometry.intrinsics import (
    GOPRO_FOCAL_PX,
    Intrinsics,
    IntrinsicsError,
    gopro_default,
    intrinsics_from_colmap_line,
    intrinsics_from_mapping,
)


def test_gopro_default_is_the_paper_matrix():
    K = gopro_default().K
    assert np.allclose(K, [[GOPRO_FOCAL_PX, 0, 960], [0, GOPRO_FOCAL_PX, 540], [0, 0, 1]])
    assert GOPRO_FOCAL_PX == pytest.approx(2304.002572862)


@pytest.mark.parametrize("size", [(640, 360), (1280, 720), (456, 256)])
def test_gopro_default_scales_with_resolution(size):
    w, h = size
    cam = gopro_default(w, h)
    assert (cam.width, cam.height) == size
    assert cam.fx == pytest.approx(GOPRO_FOCAL_PX * w / 1920)
    assert cam.fy == pytest.approx(GOPRO_FOCAL_PX * h / 1080)
    assert (cam.cx, cam.cy) == (w / 2, h / 2)
    # same horizontal field of view as the full-resolution camera
    full = gopro_default()
    assert np.arctan(cam.cx / cam.fx) == pytest.approx(np.arctan(full.cx / full.fx))


def test_scaled_keeps_rays():
    cam = Intrinsics(1000.0, 1010.0, 639.5, 359.5, 1280, 720)
    small = cam.scaled(640, 360)
    # the centre of pixel (u, v) at full size covers pixel ((u+0.5)/2-0.5, ...) at half size
    uv = np.array([[100.0, 200.0], [639.5, 359.5]])
    uv_small = (uv + 0.5) / 2 - 0.5
    assert np.allclose(cam.unproject(uv), small.unproject(uv_small))


def test_project_unproject_round_trip():
    cam = gopro_default(640, 360)
    pts = np.array([[0.1, -0.2, 1.5], [0.0, 0.0, 0.7]])
    back = cam.unproject(cam.project(pts), pts[:, 2])
    assert np.allclose(back, pts)


def test_from_mapping_variants():
    a = intrinsics_from_mapping(
        {"K": [[500, 0, 320], [0, 505, 240], [0, 0, 1]], "width": 640, "height": 480}
    )
    assert (a.fx, a.fy, a.cx, a.cy) == (500, 505, 320, 240)
    b = intrinsics_from_mapping(
        {"fx": 500, "cx": 320, "cy": 240, "image_width": 640, "image_height": 480,
         "distortion_coefficients": {"rows": 1, "cols": 4, "data": [0.1, 0.0, 0.0, 0.0]}}
    )  # fmt: skip
    assert b.fy == 500 and b.dist == (0.1, 0.0, 0.0, 0.0)
    c = intrinsics_from_mapping(
        {"camera_matrix": {"rows": 3, "cols": 3, "data": [1, 0, 2, 0, 3, 4, 0, 0, 1]},
         "w": 10, "h": 8}
    )  # fmt: skip
    assert (c.fx, c.fy, c.cx, c.cy) == (1, 3, 2, 4)


@pytest.mark.parametrize(
    "d, msg",
    [
        ({"fx": 500, "cx": 1, "cy": 1}, "image size"),
        ({"cx": 1, "cy": 1, "width": 2, "height": 2}, "fx"),
        ({"K": [1, 2, 3], "width": 2, "height": 2}, "9 values"),
        ({"fx": -1, "cx": 1, "cy": 1, "width": 2, "height": 2}, "positive"),
    ],
)
def test_from_mapping_errors(d, msg):
    with pytest.raises(IntrinsicsError, match=msg):
        intrinsics_from_mapping(d)


def test_colmap_lines():
    a = intrinsics_from_colmap_line("1 PINHOLE 1920 1080 2304.0 2305.0 960.0 540.0")
    assert (a.fx, a.fy, a.cx, a.cy, a.width, a.height) == (2304, 2305, 959.5, 539.5, 1920, 1080)
    b = intrinsics_from_colmap_line("2 SIMPLE_RADIAL 640 360 500 320 180 0.01")
    assert b.fx == b.fy == 500 and b.dist[0] == 0.01
    c = intrinsics_from_colmap_line("3 OPENCV 640 360 500 501 320 180 0.1 0.2 0.001 0.002")
    assert c.dist == (0.1, 0.2, 0.001, 0.002)
    with pytest.raises(IntrinsicsError, match="unsupported"):
        intrinsics_from_colmap_line("4 FISHEYE_WHATEVER 640 360 1 2 3")
    with pytest.raises(IntrinsicsError, match="needs 4"):
        intrinsics_from_colmap_line("5 PINHOLE 640 360 1 2 3")
