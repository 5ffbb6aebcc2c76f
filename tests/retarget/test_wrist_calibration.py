import json

import cv2
import numpy as np
import pytest

from videodex.geometry.intrinsics import IntrinsicsError, gopro_default
from videodex.retarget.wrist_calibration import load_intrinsics, resolve_intrinsics


def test_json_calibration(tmp_path):
    p = tmp_path / "cam.json"
    p.write_text(json.dumps({"fx": 700, "fy": 705, "cx": 320, "cy": 240, "width": 640,
                             "height": 480, "dist": [0.1, -0.05, 0, 0]}))  # fmt: skip
    cam = load_intrinsics(p)
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height) == (700, 705, 320, 240, 640, 480)
    assert cam.dist == (0.1, -0.05, 0.0, 0.0)


@pytest.mark.parametrize("suffix", [".yaml", ".xml"])
def test_opencv_filestorage_calibration(tmp_path, suffix):
    p = tmp_path / f"cam{suffix}"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 1280)
    fs.write("image_height", 720)
    fs.write("camera_matrix", np.array([[900.0, 0, 640], [0, 901.0, 360], [0, 0, 1]]))
    fs.write("distortion_coefficients", np.array([[0.01, 0.02, 0.0, 0.0, 0.003]]))
    fs.release()
    cam = load_intrinsics(p)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (900, 901, 640, 360)
    assert cam.dist == pytest.approx((0.01, 0.02, 0.0, 0.0, 0.003))


def test_colmap_cameras_txt(tmp_path):
    p = tmp_path / "cameras.txt"
    p.write_text("# Camera list\n1 PINHOLE 1920 1080 2304 2304 960.5 540.5\n"
                 "2 SIMPLE_PINHOLE 640 360 768 320.5 180.5\n")  # fmt: skip
    assert load_intrinsics(p).cx == 960.0
    assert load_intrinsics(p, camera_id=2).fx == 768


def test_bad_files(tmp_path):
    with pytest.raises(IntrinsicsError, match="no such"):
        load_intrinsics(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(IntrinsicsError, match=r"bad\.json"):
        load_intrinsics(bad)
    other = tmp_path / "cam.ini"
    other.write_text("x")
    with pytest.raises(IntrinsicsError, match="unknown calibration format"):
        load_intrinsics(other)


def test_resolve_scales_to_the_clip(tmp_path):
    assert resolve_intrinsics(640, 360) == gopro_default(640, 360)
    p = tmp_path / "cam.json"
    p.write_text(json.dumps({"fx": 1000, "cx": 639.5, "cy": 359.5, "width": 1280, "height": 720}))
    cam = resolve_intrinsics(640, 360, p)
    assert cam.fx == 500 and cam.cx == pytest.approx(319.5)
