"""The cross-domain probe: a ridge fitted on human first images, applied to robot ones."""

from __future__ import annotations

import numpy as np
import pytest

from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import Embodiment, Source, Task, Trajectory
from videodex.experiments import diagnostics as dg


def _goals(rng, n: int) -> np.ndarray:
    """(n, 3) grasp points, cm: x 45-60, y -10..10, z 15-18."""
    return np.c_[rng.uniform(45, 60, n), rng.uniform(-10, 10, n), rng.uniform(15, 18, n)]


def _render(goals: np.ndarray, mix: np.ndarray, rng, noise: float = 0.05) -> np.ndarray:
    """Features that encode the goals linearly (one camera), plus noise columns."""
    return np.c_[goals @ mix + rng.normal(0, noise, (len(goals), mix.shape[1])),
                 rng.normal(size=(len(goals), 5))]  # fmt: skip


def test_a_mapping_that_transfers_scores_near_its_own_cv():
    rng = np.random.default_rng(0)
    mix = rng.normal(size=(3, 10))
    h, r = _goals(rng, 80), _goals(rng, 40)
    e = dg.cross_domain_errors(_render(h, mix, rng), h, _render(r, mix, rng), r, ridge=1e-4)
    assert e["transfer"] < 0.1 * e["robot_mean"]
    assert e["human_cv"] < 0.1 * e["robot_mean"] and e["robot_cv"] < 0.1 * e["robot_mean"]
    assert e["transfer_centred"] <= e["transfer"] + 1e-9


def test_a_mirrored_camera_does_not_transfer():
    """The robot camera sees the table mirrored (y -> -y): the human fit answers the mirror
    image, worse than always answering the robot mean, offset removed or not."""
    rng = np.random.default_rng(0)
    mix = rng.normal(size=(3, 10))
    h, r = _goals(rng, 80), _goals(rng, 40)
    mirrored = r * np.array([1.0, -1.0, 1.0])
    e = dg.cross_domain_errors(_render(h, mix, rng), h, _render(mirrored, mix, rng), r, ridge=1e-4)
    assert e["human_cv"] < 0.1 * e["robot_mean"]  # the human fit itself is good
    assert e["transfer"] > e["robot_mean"] and e["transfer_centred"] > e["robot_mean"]
    assert "does not transfer" in dg.cross_reading({"pick": {"human": 80, "robot": 40,
                                                             "random": e}})[0]  # fmt: skip


def test_a_shifted_frame_transfers_only_once_its_offset_is_removed():
    rng = np.random.default_rng(0)
    mix = rng.normal(size=(3, 10))
    h, r = _goals(rng, 80), _goals(rng, 40)
    shifted = r + np.array([8.0, 0.0, 0.0])  # the robot frame 8 cm further forward
    e = dg.cross_domain_errors(_render(h, mix, rng), h, _render(r, mix, rng), shifted, ridge=1e-4)
    assert e["transfer"] > e["robot_mean"] and e["transfer_centred"] < 0.1 * e["robot_mean"]
    assert e["offset"] == pytest.approx(8.0, abs=1.5)
    text = dg.cross_reading({"pick": {"human": 80, "robot": 40, "random": e}})[0]
    assert "once its offset is removed" in text


def test_fit_ridge_keeps_the_fits_own_standardisation():
    rng = np.random.default_rng(2)
    x, y = rng.normal(size=(30, 4)), rng.normal(size=(30, 2))
    fit = dg.fit_ridge(np.c_[x, np.ones(30)], y)  # a constant column is dropped
    shifted = np.c_[x + 5.0, np.ones(30)]
    assert not np.allclose(fit.predict(shifted), fit.predict(np.c_[x, np.ones(30)]))
    with pytest.raises(ValueError, match=r"\(N, 5\)"):
        fit.predict(x)


def test_grasp_point_is_the_bottom_of_the_reach_not_a_later_slide():
    t = np.arange(200)
    wrist = np.zeros((1, 200, 6))
    wrist[0, :, 0] = 0.3 + 0.002 * t  # moving forward all along
    z = np.where(t < 80, 0.36 - 0.2 * t / 80, 0.16)  # down, then a slide at the bottom
    wrist[0, :, 2] = np.where(t > 150, 0.16 + 0.002 * (t - 150), z) - 0.001 * (t > 100)
    wrist[0] += np.random.default_rng(0).normal(0, 0.001, wrist.shape[1:])  # jitter
    g = dg.grasp_points(wrist)
    assert g.shape == (1, 3)
    assert g[0, 2] == pytest.approx(0.165, abs=0.006)
    assert 0.3 + 0.002 * 70 < g[0, 0] < 0.3 + 0.002 * 85  # at the arrival (step ~ 75-80)
    with pytest.raises(ValueError, match="wrist must be"):
        dg.grasp_points(np.zeros((200, 6)))


def _dip(goal: np.ndarray) -> np.ndarray:
    """A reach from (0.3, 0, 0.36) down to `goal` (m) at step 100, then a lift."""
    t = np.linspace(0, 1, 200)[:, None]
    start = np.array([0.3, 0.0, 0.36])
    down = start + (goal - start) * np.minimum(t * 2, 1)
    lift = np.where(t > 0.5, (t - 0.5) * 0.3, 0.0) * np.array([0, 0, 1])
    return np.c_[down + lift, np.zeros((200, 3))]


def _store(path, goals: np.ndarray, source: Source, mirror: bool, seed: int) -> TrajectoryStore:
    rng = np.random.default_rng(seed)
    with TrajectoryStore(path, create=True) as store:
        for g in goals:
            img = np.full((32, 32, 3), 40, np.uint8)
            col = (g[1] + 0.1) / 0.2 * 24
            r, c = int((g[0] - 0.45) / 0.15 * 24), int(24 - col if mirror else col)
            img[r : r + 6, c : c + 6] = 250  # a bright square where the grasp is
            img = np.clip(img + rng.integers(0, 8, img.shape), 0, 255).astype(np.uint8)
            store.append(Trajectory(wrist=_dip(g), hand=np.zeros((200, 16)), image=img,
                                    task=Task.PICK, embodiment=Embodiment.LEAP, source=source))  # fmt: skip
    return TrajectoryStore(path)


@pytest.mark.parametrize("mirror", [False, True])
def test_cross_domain_probe_on_datasets(tmp_path, mirror):
    rng = np.random.default_rng(3)

    def goals(n):
        return np.c_[rng.uniform(0.45, 0.6, n), rng.uniform(-0.1, 0.1, n), np.full(n, 0.16)]

    human = _store(tmp_path / "h", goals(60), Source.HUMAN, False, 1)
    robot = _store(tmp_path / "r", goals(30), Source.ROBOT, mirror, 2)
    p = dg.cross_domain_probe(human.root, robot.root, "tiny", None, 32)
    assert p["human"] == 60 and p["robot"] == 30 and set(p) == {"human", "robot", "random"}
    e = p["random"]
    assert e["human_cv"] < 0.7 * e["robot_mean"]  # the features see the square
    if mirror:
        assert e["transfer"] > 0.9 * e["robot_mean"]
    else:
        assert e["transfer"] < 0.7 * e["robot_mean"]
    text = "\n".join(dg.markdown({}, {}, {}, "tiny", {"pick": p}))
    assert "| pick | random init | 60 / 30 |" in text and "transfer" in text
    few = dg.cross_domain_probe(human.root, _store(tmp_path / "one", goals(1), Source.ROBOT,
                                                   False, 4).root, "tiny", None, 32)  # fmt: skip
    assert few == {"human": 60, "robot": 1}
    assert "too few" in dg.cross_reading({"pick": few})[0]


def _reach_to(goal: np.ndarray, *, source: Source, provenance: dict) -> Trajectory:
    """A reach from home down to `goal` (3,) m, held there (the grasp point is `goal`)."""
    s = np.clip(np.arange(200) / 120.0, 0, 1)[:, None]
    wrist = np.zeros((200, 6))
    wrist[:, :3] = np.array([0.3, -0.2, 0.36]) * (1 - s) + goal * s
    return Trajectory(wrist=wrist, hand=np.zeros((200, 16)), image=np.zeros((8, 8, 3), np.uint8),
                      task=Task.PICK, embodiment=Embodiment.LEAP, source=source,
                      provenance=provenance)  # fmt: skip


def _annotated_clip(folder, i: int, obj_cam: np.ndarray) -> str:
    """A (fake) video path whose annotation puts the object at `obj_cam` (3,) m in its camera."""
    import json

    from videodex.geometry.intrinsics import gopro_default

    K = gopro_default(256, 144)
    T_obj = np.eye(4)
    T_obj[:3, 3] = obj_cam
    meta = {"intrinsics": {"fx": K.fx, "fy": K.fy, "cx": K.cx, "cy": K.cy, "width": 256,
                           "height": 144}}  # fmt: skip
    video = folder / f"P01_{i:04d}.MP4"
    np.savez(folder / f"P01_{i:04d}.gt.npz", meta=json.dumps(meta), times=np.array([0.0, 1.0]),
             T_world_cam=np.stack([np.eye(4)] * 2), T_world_object=np.stack([T_obj] * 2))  # fmt: skip
    return str(video)


@pytest.mark.parametrize("follows", [True, False])
def test_target_probe_asks_whether_human_grasps_follow_the_objects_pixel(tmp_path, follows):
    """With perfect perception: human grasp points that follow the object's pixel (as the
    robot's do) score near 0 within the human clips and transfer; ones that ignore it score
    their own spread."""
    from videodex.experiments.visual_data import camera_pixels
    from videodex.geometry.intrinsics import gopro_default
    from videodex.robots.cameras import TABLE_TOP_Z

    rng = np.random.default_rng(0)
    tmp_path.joinpath("h").mkdir()
    with TrajectoryStore(tmp_path / "human", create=True) as human:
        for i in range(40):
            uv = rng.uniform(-0.6, 0.6, 2)
            obj = np.r_[uv * 72 / gopro_default(256, 144).fx, 1.0]  # seen at uv, 1 m ahead
            goal = np.array([0.5 - 0.2 * uv[1], -0.2 * uv[0], 0.2])  # the robot's own mapping
            if not follows:
                goal = np.array([rng.uniform(0.4, 0.6), rng.uniform(-0.12, 0.12), 0.2])
            video = _annotated_clip(tmp_path / "h", i, obj)
            human.append(_reach_to(goal, source=Source.HUMAN,
                                   provenance={"clip": {"video": video, "start": 0.0}}))  # fmt: skip
    with TrajectoryStore(tmp_path / "robot", create=True) as robot:
        xy = np.c_[rng.uniform(0.45, 0.65, 30), rng.uniform(-0.12, 0.12, 30)]
        uv = camera_pixels(np.c_[xy, np.full(30, TABLE_TOP_Z)], "head")
        for p, q in zip(xy, uv, strict=True):
            goal = np.array([0.5 - 0.2 * q[1], -0.2 * q[0], 0.2])
            robot.append(_reach_to(goal, source=Source.ROBOT,
                                   provenance={"sim": {"state": {"object_xy": list(p)}}}))  # fmt: skip
    t = dg.target_probe(tmp_path / "human", tmp_path / "robot", "head")
    assert t["human"] == 40 and t["robot"] == 30
    if follows:
        assert t["human_cv"] < 0.1 * t["human_spread"]
        assert t["transfer"] < 0.1 * t["robot_mean"]
    else:
        assert t["human_cv"] > 0.8 * t["human_spread"]
    text = "\n".join(dg.target_markdown({"pick": t}, "head"))
    assert "| pick | 40 / 30 |" in text and "explains" in text


def test_target_probe_leaves_out_clips_without_an_annotation(tmp_path):
    with TrajectoryStore(tmp_path / "human", create=True) as human:
        for _ in range(3):
            human.append(_reach_to(np.array([0.5, 0.0, 0.2]), source=Source.HUMAN,
                                   provenance={"clip": {"video": str(tmp_path / "x.MP4")}}))  # fmt: skip
    with TrajectoryStore(tmp_path / "robot", create=True) as robot:
        robot.append(_reach_to(np.array([0.5, 0.0, 0.2]), source=Source.ROBOT,
                               provenance={"sim": {"state": {"object_xy": [0.5, 0.0]}}}))  # fmt: skip
    t = dg.target_probe(tmp_path / "human", tmp_path / "robot", "head")
    assert t == {"human": 0, "robot": 1}
    assert "too few annotated" in "\n".join(dg.target_markdown({"pick": t}, "head"))
