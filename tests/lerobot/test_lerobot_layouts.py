"""LeRobot import of any layout: column mappings, camera choice, image features, resampling, and
all-or-nothing appends. The datasets are written here the way lerobot lays them out (pyarrow +
PyAV), with layouts our own exporter never writes: 1 or 2 cameras, video or image features,
7-, 22- and 23-dim actions, any fps and length."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from videodex.cli import app
from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import NOMINAL_WRIST, Embodiment, Source, Task
from videodex.geometry import so3
from videodex.lerobot import (
    LeRobotFormatError,
    MappingError,
    append_lerobot,
    import_lerobot,
)
from videodex.lerobot import format as fmt
from videodex.lerobot.video import Mp4Reader, Mp4Writer

EXAMPLE = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "lerobot_example"
CAM0, CAM1 = "observation.images.cam0", "observation.images.cam1"
MAP23 = "action[0:3]=wrist_pos,action[3:7]=wrist_quat,action[7:23]=hand"
runner = CliRunner()


def write_dataset(
    root: Path,
    actions: list[np.ndarray],
    *,
    fps: int,
    cameras: dict[str, str],
    size: tuple[int, int] = (32, 48),
    names: list[str] | None = None,
    tasks: tuple[str, ...] = ("pick up the cup", "place the cup on the plate"),
    seed: int = 0,
) -> dict[str, list[np.ndarray]]:
    """A LeRobotDataset v3.0 folder as lerobot lays it out; returns each camera's frames per
    episode. cameras: key -> "video" | "image"; observation.state = action shifted by one."""
    rng = np.random.default_rng(seed)
    dim = actions[0].shape[1]
    vec = {"dtype": "float32", "shape": [dim], "names": names}
    features = {"observation.state": vec, "action": vec}
    for key, kind in cameras.items():
        features[key] = {
            "dtype": kind,
            "shape": [*size, 3],
            "names": ["height", "width", "channels"],
        }
    features |= fmt.DEFAULT_FEATURES
    frames = {
        k: [rng.integers(0, 256, (len(a), *size, 3), dtype=np.uint8) for a in actions]
        for k in cameras
    }
    cols: dict[str, list] = {k: [] for k in ("observation.state", "action", *fmt.DEFAULT_FEATURES)}
    cols |= {k: [] for k, kind in cameras.items() if kind == "image"}
    episodes, index = [], 0
    writers = {
        k: Mp4Writer(root / fmt.VIDEO_PATH.format(video_key=k, chunk_index=0, file_index=0),
                     fps=fps, height=size[0], width=size[1], gop=2)
        for k, kind in cameras.items() if kind == "video"
    }  # fmt: skip
    for e, act in enumerate(actions):
        n = len(act)
        state = np.concatenate([act[:1], act[:-1]])
        cols["action"] += list(act)
        cols["observation.state"] += list(state)
        cols["timestamp"] += list((np.arange(n) / fps).astype(np.float32))
        cols["frame_index"] += list(range(n))
        cols["episode_index"] += [e] * n
        cols["index"] += list(range(index, index + n))
        cols["task_index"] += [e % len(tasks)] * n
        index += n
        row = {"episode_index": e, "length": n, "tasks": [tasks[e % len(tasks)]],
               "data/chunk_index": 0, "data/file_index": 0}  # fmt: skip
        for k, kind in cameras.items():
            if kind == "image":
                cols[k] += [
                    {"bytes": cv2.imencode(".png", f[:, :, ::-1])[1].tobytes(), "path": None}
                    for f in frames[k][e]
                ]
            else:
                t0, t1 = writers[k].write_episode(frames[k][e])
                v = f"videos/{k}/"
                row |= {v + "chunk_index": 0, v + "file_index": 0,
                        v + "from_timestamp": t0, v + "to_timestamp": t1}  # fmt: skip
        episodes.append(row)
    for w in writers.values():
        w.close()
    schema = fmt.data_schema(features)
    table = pa.table(
        {
            f.name: pa.array(np.asarray(cols[f.name]).tolist() if f.name in vec_names(features)
                             else cols[f.name], type=f.type)
            for f in schema
        },
        schema=schema,
    )  # fmt: skip
    (root / "data/chunk-000").mkdir(parents=True)
    pq.write_table(table, root / fmt.DATA_PATH.format(chunk_index=0, file_index=0))
    (root / "meta/episodes/chunk-000").mkdir(parents=True)
    pq.write_table(
        pa.Table.from_pylist(episodes), root / fmt.EPISODES_PATH.format(chunk_index=0, file_index=0)
    )
    pq.write_table(fmt.tasks_table(list(tasks)), root / fmt.TASKS_PATH)
    info = fmt.info_dict(
        fps=fps,
        features=features,
        total_episodes=len(actions),
        total_frames=index,
        total_tasks=len(tasks),
        robot_type="so_custom",
    )
    (root / fmt.INFO_PATH).write_text(json.dumps(info, indent=4))
    return frames


def vec_names(features: dict) -> set[str]:
    return {k for k, f in features.items() if f["dtype"] == "float32" and f["shape"] != [1]}


def actions_23(rng: np.random.Generator, lengths: tuple[int, ...]) -> list[np.ndarray]:
    """pos (3) + quaternion w,x,y,z (4) of a wrist turning smoothly near palm-down + 16 joints."""
    out = []
    for n in lengths:
        t = np.linspace(0, 1, n)[:, None]
        pos = 0.3 + 0.1 * np.sin(3 * t + rng.uniform(size=3))
        rv = 0.4 * t * rng.normal(size=3) + 0.1 * rng.normal(size=3)
        quat = so3.matrix_to_quat(NOMINAL_WRIST @ so3.exp_so3(rv))
        hand = 0.5 * np.sin(2 * t + rng.uniform(size=16))
        out.append(np.concatenate([pos, quat, hand], axis=1).astype(np.float32))
    return out


def test_23_dim_two_camera_dataset_imports_with_a_mapping(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    acts = actions_23(rng, (45, 70))
    frames = write_dataset(tmp_path / "ds", acts, fps=30, cameras={CAM0: "video", CAM1: "video"})
    with pytest.raises(LeRobotFormatError, match=r"action has 23 dims.*--map"):
        import_lerobot(tmp_path / "ds")
    trajs = import_lerobot(tmp_path / "ds", mapping=MAP23, camera_key=CAM1)
    assert [t.task for t in trajs] == [Task.PICK, Task.PLACE]
    for t, a, f in zip(trajs, acts, frames[CAM1], strict=True):
        assert (t.n_steps, t.embodiment, t.source) == (200, Embodiment.LEAP, Source.ROBOT)
        np.testing.assert_array_equal(t.image, f[0])  # cam1's first frame, not cam0's
        # endpoints exact, the middle linear in time
        np.testing.assert_allclose(t.wrist[[0, -1], :3], a[[0, -1], :3], atol=1e-7)
        np.testing.assert_allclose(t.hand[[0, -1]], a[[0, -1], 7:], atol=1e-7)
        tt = np.linspace(0, (len(a) - 1) / 30, 200)
        mid = np.interp(tt[77], np.arange(len(a)) / 30, a[:, 9])
        assert t.hand[77, 2] == pytest.approx(mid, abs=1e-5)
        # the quaternion in the base frame became the rotation relative to the nominal wrist
        R = so3.quat_to_matrix(a[[0, -1], 3:7].astype(np.float64))
        np.testing.assert_allclose(
            so3.exp_so3(t.wrist[[0, -1], 3:].astype(np.float64)), NOMINAL_WRIST.T @ R, atol=1e-5
        )
        assert np.abs(np.diff(t.wrist[:, 3:], axis=0)).max() < 0.05  # continuous
        p = t.provenance
        assert p["lerobot_camera"] == CAM1 and p["lerobot_mapping"].startswith(MAP23)
        assert p["lerobot_resample"] == {
            "method": "linear in time", "from_steps": len(a), "from_fps": 30,
            "duration_s": pytest.approx((len(a) - 1) / 30, abs=1e-6), "to_steps": 200,
        }  # fmt: skip
        # observation.state[0] has the action's layout: it gives the initial state
        np.testing.assert_allclose(t.initial_state[:3], a[0, :3], atol=1e-7)
    default_cam = import_lerobot(tmp_path / "ds", mapping=MAP23)
    np.testing.assert_array_equal(default_cam[1].image, frames[CAM0][1][0])
    with pytest.raises(LeRobotFormatError, match=r"'observation.images.cam9'.*cameras"):
        import_lerobot(tmp_path / "ds", mapping=MAP23, camera_key="observation.images.cam9")


def test_rotation_forms_agree(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    base = actions_23(rng, (30,))[0]
    q = base[:, 3:7].astype(np.float64)
    R = so3.quat_to_matrix(q)
    rel = so3.log_so3(NOMINAL_WRIST.T @ R)
    layouts = {  # the same wrist stored four ways (each 23 or 22 dims)
        "wrist_quat": base,
        "wrist_quat_xyzw": np.concatenate([base[:, :3], q[:, [1, 2, 3, 0]], base[:, 7:]], 1),
        "wrist_rpy": np.concatenate([base[:, :3], so3.matrix_to_rpy(R), base[:, 7:]], 1),
        "wrist_rotvec": np.concatenate([base[:, :3], so3.log_so3(R), base[:, 7:]], 1),
    }
    for form, act in layouts.items():
        root = tmp_path / form
        write_dataset(root, [act.astype(np.float32)], fps=15, cameras={CAM0: "video"})
        k = act.shape[1] - 16
        spec = f"action[0:3]=wrist_pos,action[3:{k}]={form},action[{k}:]=hand"
        t = import_lerobot(root, mapping=spec, resample_to=None)[0]
        np.testing.assert_allclose(t.wrist[:, 3:], rel, atol=2e-5, err_msg=form)
    # already relative to the nominal wrist: taken as it stands
    act = np.concatenate([base[:, :3], rel, base[:, 7:]], 1).astype(np.float32)
    write_dataset(tmp_path / "rel", [act], fps=15, cameras={CAM0: "video"})
    spec = "action[0:3]=wrist_pos,action[3:6]=wrist_rotvec,action[6:22]=hand,wrist_frame=nominal"
    t = import_lerobot(tmp_path / "rel", mapping=spec, resample_to=None)[0]
    np.testing.assert_array_equal(t.wrist[:, 3:], act[:, 3:6])


def test_image_features_names_and_the_default_22_dim_layout(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    acts = [rng.normal(0, 0.3, (n, 22)).astype(np.float32) for n in (20, 9)]
    names = [f"w{i}" for i in range(6)] + [f"j{i}" for i in range(16)]
    frames = write_dataset(
        tmp_path / "ds", acts, fps=10, cameras={CAM0: "image"}, names=names, size=(24, 40)
    )
    info = json.loads((tmp_path / "ds" / fmt.INFO_PATH).read_text())
    assert info["features"][CAM0]["dtype"] == "image"
    trajs = import_lerobot(tmp_path / "ds")  # 22 dims: videodex's own layout, no mapping
    for t, a, f in zip(trajs, acts, frames[CAM0], strict=True):
        np.testing.assert_array_equal(t.image, f[0])  # PNG decodes exactly
        np.testing.assert_array_equal(t.actions[[0, -1]], a[[0, -1]])
        assert t.n_steps == 200 and t.provenance["lerobot_resample"]["from_steps"] == len(a)
    # columns by name, from observation.state; names are checked
    spec = "observation.state[w0,w1,w2,w3,w4,w5]=wrist,observation.state[6:22]=hand"
    t = import_lerobot(tmp_path / "ds", mapping=spec, resample_to=None)[0]
    state = np.concatenate([acts[0][:1], acts[0][:-1]])
    np.testing.assert_array_equal(t.actions, state)
    assert t.provenance["lerobot_mapped_names"]["wrist"] == names[:6]
    with pytest.raises(MappingError, match=r"has no column 'elbow'; its names are \['w0'"):
        import_lerobot(tmp_path / "ds", mapping="action[elbow,w1,w2,w3,w4,w5]=wrist")


def test_seven_dim_gripper_with_a_range_and_mapping_files(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    acts = []
    for n in (12, 31):
        a = rng.normal(0, 0.2, (n, 7)).astype(np.float32)
        a[:, 6] = np.linspace(0.0, 100.0, n)  # a gripper opening in percent
        acts.append(a)
    write_dataset(tmp_path / "ds", acts, fps=50, cameras={CAM0: "video"})
    with pytest.raises(MappingError, match=r"gripper action\[6\] spans \[0, 100\].*gripper_range"):
        import_lerobot(tmp_path / "ds")
    spec = "action[0:6]=wrist,action[6]=gripper,gripper_range=0:100"
    trajs = import_lerobot(tmp_path / "ds", mapping=spec)
    assert all(t.embodiment is Embodiment.GRIPPER and t.n_steps == 200 for t in trajs)
    np.testing.assert_allclose(trajs[1].hand[[0, -1], 0], [0.0, 1.0], atol=1e-6)
    as_json = tmp_path / "map.json"
    as_json.write_text(json.dumps({"wrist": "action[0:6]", "gripper": "action[6]",
                                   "gripper_range": "0:100"}))  # fmt: skip
    as_toml = tmp_path / "map.toml"
    as_toml.write_text('wrist = "action[0:6]"\ngripper = "action[6]"\ngripper_range = [0, 100]\n')
    for spec_file in (as_json, as_toml):
        back = import_lerobot(tmp_path / "ds", mapping=spec_file)
        np.testing.assert_array_equal(back[1].actions, trajs[1].actions)
    with pytest.raises(MappingError, match="gives a gripper trajectory"):
        import_lerobot(tmp_path / "ds", mapping=spec, embodiment=Embodiment.LEAP)


@pytest.mark.parametrize(
    "spec, message",
    [("action[7:24]=hand", r"action\[7:24\] is outside action's 23 dims"),
     ("action[0:4]=wrist_pos,action[4:7]=wrist_rotvec,action[7:23]=hand",
      r"wrist_pos needs 3 dims, action\[0:4\] has 4"),
     ("action[0:3]=wrist_pos,action[3:7]=wrist_quat,action[7:23]=fingers", "unknown target"),
     ("observation.effort[0:3]=wrist_pos", r"'observation.effort' is no float feature"),
     ("action[0:3]=wrist_pos,action[2:6]=wrist_quat,action[7:23]=hand", "overlaps"),
     ("action[0:3]=wrist_pos,action[3:7]=wrist_quat", "needs exactly one of `hand`"),
     ("action[0:3]=wrist_pos,action[7:23]=hand", "needs `wrist`"),
     ("action[0:3]=wrist_pos,action[3:7]=wrist_quat,action[7:23]=hand,wrist_frame=world",
      "wrist_frame must be base or nominal"),
     ("action 0:3 = wrist_pos", "is not FEATURE"), ("wrist_pos", "expected FEATURE")],
)  # fmt: skip
def test_bad_mappings_get_one_line_errors(tmp_path: Path, spec: str, message: str) -> None:
    if not (tmp_path / "ds").exists():
        write_dataset(tmp_path / "ds", actions_23(np.random.default_rng(4), (10,)), fps=20,
                      cameras={CAM0: "video"})  # fmt: skip
    with pytest.raises(MappingError, match=message) as err:
        import_lerobot(tmp_path / "ds", mapping=spec)
    assert "\n" not in str(err.value) and "info.json" in str(err.value)


def test_cli_import_is_all_or_nothing_then_imports_and_skips(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    acts = actions_23(rng, (25, 25, 40))
    acts[2][-1, 3:7] = 0.0  # the last frame of the last episode: a zero quaternion
    write_dataset(tmp_path / "bad", acts, fps=20, cameras={CAM0: "video", CAM1: "image"})
    out = tmp_path / "out"
    res = runner.invoke(app, ["data", "import-lerobot", str(tmp_path / "bad"), str(out),
                              "--map", MAP23, "--camera", CAM1])  # fmt: skip
    assert res.exit_code == 2 and "wrist_quat action[3:7]" in res.output, res.output
    assert not out.exists()  # two good episodes came first: none of them was written
    acts[2][-1, 3:7] = acts[2][-2, 3:7]
    frames = write_dataset(tmp_path / "good", acts, fps=20, cameras={CAM0: "video", CAM1: "image"})
    args = ["data", "import-lerobot", str(tmp_path / "good"), str(out), "--camera", CAM1]
    args += ["--map", "action[0:3]=wrist_pos,action[3:7]=wrist_quat", "--map", "action[7:23]=hand"]
    res = runner.invoke(app, args)
    assert res.exit_code == 0 and "imported 3 episodes" in res.output, res.output
    store = TrajectoryStore(out)
    np.testing.assert_array_equal(store.arrays("image")[2], frames[CAM1][2][0])
    assert store.info.n_steps == 200
    res = runner.invoke(app, args)
    assert "imported 0 episodes" in res.output and "3 already there" in res.output
    # a dataset of another image size is refused before anything is written
    write_dataset(tmp_path / "small", acts[:1], fps=20, cameras={CAM0: "video"}, size=(8, 8))
    res = runner.invoke(app, ["data", "import-lerobot", str(tmp_path / "small"), str(out),
                              "--map", MAP23])  # fmt: skip
    assert res.exit_code == 2 and "image (8, 8, 3)" in res.output
    assert len(TrajectoryStore(out)) == 3


@pytest.mark.real_data
def test_lerobot_example_still_appends(tmp_path: Path) -> None:
    if not (EXAMPLE / "meta" / "info.json").is_file():
        pytest.skip(f"LeRobot example dataset not found at {EXAMPLE} (needs the shared/ folder)")
    s = append_lerobot(EXAMPLE, tmp_path / "ds")
    assert (s.added, s.skipped, s.embodiment) == (2, 0, Embodiment.LEAP)
    store = TrajectoryStore(tmp_path / "ds")
    assert store.info.n_steps == 200 and store.arrays("image").shape == (2, 96, 96, 3)
    with Mp4Reader(EXAMPLE / f"videos/{CAM0}/chunk-000/file-000.mp4") as r:
        np.testing.assert_array_equal(store.arrays("image")[1], r.frame_at(30 / 20))
