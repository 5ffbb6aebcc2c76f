"""The demo report's Diagnostics: trajectory statistics and the localisation probe."""

from __future__ import annotations

import numpy as np
import pytest

from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import Embodiment, Source, Task, Trajectory
from videodex.experiments import diagnostics as dg


def _line_traj(length: float, z0: float, xy: tuple[float, float], image: np.ndarray) -> Trajectory:
    wrist = np.zeros((200, 6))
    wrist[:, 0] = np.linspace(0.3, 0.3 + length, 200)  # a straight reach along x
    wrist[:, 2] = z0
    return Trajectory(
        wrist=wrist,
        hand=np.zeros((200, 16)),
        image=image,
        task=Task.PICK,
        embodiment=Embodiment.LEAP,
        source=Source.ROBOT,
        provenance={"sim": {"state": {"object_xy": list(xy)}}},
    )


def _store(tmp_path, n: int, *, image_from_xy: bool) -> TrajectoryStore:
    rng = np.random.default_rng(0)
    with TrajectoryStore(tmp_path / "ds", create=True) as store:
        for _ in range(n):
            xy = (rng.uniform(0.45, 0.6), rng.uniform(-0.1, 0.1))
            img = np.full((32, 32, 3), 40, np.uint8)
            if image_from_xy:  # a bright square where the object is
                r, c = int((xy[0] - 0.45) / 0.15 * 24), int((xy[1] + 0.1) / 0.2 * 24)
                img[r : r + 6, c : c + 6] = 250
            else:
                img = rng.integers(0, 256, img.shape, dtype=np.uint8)
            store.append(_line_traj(0.25, 0.36, xy, img))
    return TrajectoryStore(tmp_path / "ds")


def test_trajectory_stats_of_a_straight_reach(tmp_path):
    store = _store(tmp_path, 3, image_from_xy=False)
    s = dg.trajectory_stats(store.root)
    assert s["episodes"] == 3
    assert s["path_m"] == pytest.approx(0.25, rel=1e-4)
    assert s["jerk_mm"] == pytest.approx(0.0, abs=1e-4)  # constant velocity (float32 store)
    assert s["start_z_m"] == pytest.approx(0.36) and s["min_z_m"] == pytest.approx(0.36)


def test_ridge_probe_finds_a_linear_signal_and_not_noise():
    rng = np.random.default_rng(1)
    y = rng.normal(size=(60, 2))
    mean_err = np.linalg.norm(y - y.mean(0), axis=1).mean()
    informative = np.c_[y @ rng.normal(size=(2, 8)), rng.normal(size=(60, 4))]
    assert dg.ridge_cv_error(informative, y, ridge=1e-4) < 0.05 * mean_err
    assert dg.ridge_cv_error(rng.normal(size=(60, 12)), y) > 0.9 * mean_err
    with pytest.raises(ValueError, match="paired rows"):
        dg.ridge_cv_error(np.zeros((4, 3)), np.zeros((4, 2)))


@pytest.mark.parametrize("informative", [True, False])
def test_localization_probe_sees_the_object_only_when_the_image_shows_it(tmp_path, informative):
    store = _store(tmp_path, 40, image_from_xy=informative)
    p = dg.localization_probe(store.root, "tiny", None, 32)
    assert set(p) == {"mean", "random", "episodes"} and p["episodes"] == 40
    if informative:
        assert p["random"] < 0.6 * p["mean"]
    else:
        assert p["random"] > 0.8 * p["mean"]


def test_markdown_and_reading_follow_the_numbers():
    stats = {"episodes": 5, "path_m": 0.4, "jerk_mm": 0.2, "start_z_m": 0.3, "min_z_m": 0.2,
             "y_range_m": 0.3}  # fmt: skip
    far = {"mean": 7.0, "random": 4.5, "prior": 3.9, "episodes": 5}
    near = {"mean": 7.0, "random": 2.5, "prior": 1.2, "episodes": 5}
    text = "\n".join(dg.markdown({"pick": stats}, {"pick": stats}, {"pick": far}, "tiny"))
    assert "| pick | human | 5 | 0.40 |" in text and "| pick | 5 | 7.0 | 4.5 | 3.9 |" in text
    assert "3.9 cm off" in dg.reading({"pick": far})[0]
    assert "within 1.2 cm" in dg.reading({"pick": near})[0]
    assert "too few" in dg.reading({"pick": {"episodes": 3}})[0]
    low = {**stats, "start_z_m": 0.25, "min_z_m": 0.22}
    assert dg.shape_reading({"pick": stats}, {"pick": stats}) == []
    assert "reaches 3 cm down" in dg.shape_reading({"pick": low}, {"pick": stats})[0]


def test_probe_needs_enough_demos(tmp_path):
    store = _store(tmp_path, 4, image_from_xy=True)
    assert dg.localization_probe(store.root, "tiny", None, 32) == {"episodes": 4}


def test_goals_follow_the_point_the_policy_acts_on(tmp_path):
    store = _store(tmp_path, 3, image_from_xy=False)
    wrist = dg.goals(store)
    # palm down (rotation vector 0): the grasp point lies ahead along x, towards +y, below
    point = dg.goals(store, np.array([0.13, -0.02, 0.05]))
    np.testing.assert_allclose(point - wrist, np.tile([0.13, 0.02, -0.05], (3, 1)), atol=1e-6)
