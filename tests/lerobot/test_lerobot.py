"""LeRobotDataset v3.0 export/import: round trips, lerobot's conventions, the real example, errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from videodex.data.trajectory import Embodiment, Source, Task, Trajectory
from videodex.lerobot import (
    LeRobotError,
    LeRobotExportError,
    LeRobotFormatError,
    export_lerobot,
    import_lerobot,
)
from videodex.lerobot.reader import VIDEODEX_META, match_task, resample_linear
from videodex.lerobot.stats import (
    STAT_KEYS,
    aggregate_stats,
    feature_stats,
    image_stats,
    sample_frame_indices,
)
from videodex.lerobot.video import Mp4Reader, Mp4Writer

EXAMPLE = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "lerobot_example"
CAM = "observation.images.cam0"
DATA0 = "data/chunk-000/file-000.parquet"
EPISODES0 = "meta/episodes/chunk-000/file-000.parquet"


def _example_or_skip() -> Path:
    if not (EXAMPLE / "meta" / "info.json").is_file():
        pytest.skip(f"LeRobot example dataset not found at {EXAMPLE} (needs the shared/ folder)")
    return EXAMPLE


def _traj(
    rng: np.random.Generator, embodiment: Embodiment, size: tuple[int, int], i: int, n: int = 200
) -> Trajectory:
    wrist = rng.normal(0.0, 0.3, (n, 6)).astype(np.float32)
    hand = (
        rng.normal(0.0, 0.5, (n, 16))
        if embodiment is Embodiment.LEAP
        else rng.uniform(0, 1, (n, 1))
    ).astype(np.float32)
    initial = np.concatenate([wrist[0], hand[0]]) + np.float32(0.01) * (i % 2)  # != step 0 once
    if embodiment is Embodiment.GRIPPER:
        initial[-1] = np.clip(initial[-1], 0, 1)
    return Trajectory(
        wrist=wrist,
        hand=hand,
        image=rng.integers(0, 256, (*size, 3), dtype=np.uint8),
        task=[Task.PICK, Task.OPEN, Task.PICK, Task.REACH][i % 4],
        embodiment=embodiment,
        source=[Source.HUMAN, Source.ROBOT, Source.GENERATED][i % 3],
        initial_state=initial,
        provenance={
            "episode_id": f"ep-{i}",
            "clip": {"video": f"v{i}.mp4", "t": [1.5, 2.25]},
            "score": 0.1 * i,
            "tags": ["a", "b"],
        },
    )


def _assert_same(a: Trajectory, b: Trajectory) -> None:
    assert b.wrist.dtype == np.float32 and b.hand.dtype == np.float32
    np.testing.assert_array_equal(a.wrist, b.wrist)
    np.testing.assert_array_equal(a.hand, b.hand)
    np.testing.assert_array_equal(a.initial_state, b.initial_state)
    assert b.image.dtype == np.uint8 and b.image.shape == a.image.shape
    np.testing.assert_array_equal(a.image, b.image)
    assert (a.task, a.embodiment, a.source) == (b.task, b.embodiment, b.source)
    assert a.provenance == b.provenance


def _strip_meta(root: Path) -> None:
    """Make an export look foreign: drop our videodex_meta column from meta/episodes."""
    path = root / EPISODES0
    table = pq.read_table(path)
    pq.write_table(table.drop_columns([VIDEODEX_META]), path)


@pytest.mark.parametrize(
    ("embodiment", "size"), [(Embodiment.LEAP, (96, 96)), (Embodiment.GRIPPER, (48, 80))]
)
def test_round_trip_is_exact(tmp_path: Path, embodiment: Embodiment, size: tuple[int, int]) -> None:
    rng = np.random.default_rng(0)
    trajs = [_traj(rng, embodiment, size, i) for i in range(4)]
    summary = export_lerobot(trajs, tmp_path / "ds")
    assert (summary.n_episodes, summary.n_frames, summary.embodiment) == (4, 800, embodiment)
    assert summary.tasks == ("pick", "open", "reach")
    assert (summary.video_codec, summary.video_pix_fmt) == ("h264", "gbrp")
    back = import_lerobot(tmp_path / "ds")
    assert len(back) == 4
    for a, b in zip(trajs, back, strict=True):
        _assert_same(a, b)


def test_full_frame_sequences_round_trip_losslessly(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    trajs = [_traj(rng, Embodiment.LEAP, (75, 101), i, n=30) for i in range(3)]
    seqs = [rng.integers(0, 256, (30, 75, 101, 3), dtype=np.uint8) for _ in trajs]
    for t, s in zip(trajs, seqs, strict=True):
        s[0] = t.image
    export_lerobot(trajs, tmp_path / "ds", images=seqs, fps=10)
    info = json.loads((tmp_path / "ds/meta/info.json").read_text())
    assert info["features"][CAM]["info"]["video.g"] == 2
    eps = pq.read_table(tmp_path / "ds" / EPISODES0).to_pylist()
    video = tmp_path / "ds/videos" / CAM / "chunk-000/file-000.mp4"
    with Mp4Reader(video) as reader:
        for ep, seq in zip(eps, seqs, strict=True):
            assert ep[f"videos/{CAM}/to_timestamp"] - ep[f"videos/{CAM}/from_timestamp"] == 3.0
            np.testing.assert_array_equal(
                reader.frames(ep[f"videos/{CAM}/from_timestamp"], 30), seq
            )
    for a, b in zip(trajs, import_lerobot(tmp_path / "ds", resample_to=None), strict=True):
        _assert_same(a, b)


def test_video_episodes_start_on_keyframes_and_decode_exactly(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    eps = [rng.integers(0, 256, (n, 32, 48, 3), dtype=np.uint8) for n in (7, 1, 12)]
    eps[2][:] = eps[2][0]  # a repeated image, as exports without `images` write
    with Mp4Writer(tmp_path / "v.mp4", fps=20, height=32, width=48, gop=250) as w:
        spans = [w.write_episode(e) for e in eps]
    assert spans == [(0.0, 0.35), (0.35, 0.4), (0.4, 1.0)]
    with av.open(str(tmp_path / "v.mp4")) as c:
        frames = list(c.decode(video=0))
    assert len(frames) == 20
    keys = {round(float(f.time), 4) for f in frames if f.key_frame}
    assert {0.0, 0.35, 0.4} <= keys
    np.testing.assert_array_equal(
        np.stack([f.to_ndarray(format="rgb24") for f in frames]), np.concatenate(eps)
    )


def test_export_writes_consistent_lerobot_bookkeeping(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    trajs = [_traj(rng, Embodiment.LEAP, (40, 40), i, n=n) for i, n in enumerate((20, 35, 50))]
    export_lerobot(trajs, tmp_path / "ds", fps=25)
    root = tmp_path / "ds"
    info = json.loads((root / "meta/info.json").read_text())
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (3, 105, 2)
    assert info["splits"] == {"train": "0:3"} and info["robot_type"] == "xarm6_leap"
    assert info["features"]["action"]["names"][:7] == [
        "wrist_x",
        "wrist_y",
        "wrist_z",
        "wrist_rx",
        "wrist_ry",
        "wrist_rz",
        "leap_0",
    ]
    data = pq.read_table(root / DATA0)
    assert pq.ParquetFile(root / DATA0).metadata.num_row_groups == 3  # one per episode
    np.testing.assert_array_equal(data["index"].to_numpy(), np.arange(105))
    eps = pq.read_table(root / EPISODES0).to_pylist()
    state = np.asarray(data["observation.state"].combine_chunks().flatten()).reshape(-1, 22)
    for ep, t in zip(eps, trajs, strict=True):
        lo, hi = ep["dataset_from_index"], ep["dataset_to_index"]
        assert hi - lo == ep["length"] == t.n_steps
        assert data["episode_index"].to_numpy()[lo:hi].tolist() == [ep["episode_index"]] * (hi - lo)
        ts = data["timestamp"].to_numpy()[lo:hi]
        np.testing.assert_array_equal(ts, (np.arange(hi - lo) / 25).astype(np.float32))
        assert ep[f"videos/{CAM}/from_timestamp"] == lo / 25
        np.testing.assert_array_equal(state[lo], t.initial_state)  # state[0] = initial_state
        np.testing.assert_array_equal(state[lo + 1 : hi], t.actions[:-1])  # then action[t-1]
    tasks = pq.read_table(root / "meta/tasks.parquet")
    assert tasks.to_pylist() == [
        {"task_index": 0, "task": "pick"},
        {"task_index": 1, "task": "open"},
    ]
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]


def test_exported_stats_describe_the_data(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    trajs = [_traj(rng, Embodiment.GRIPPER, (30, 20), i, n=n) for i, n in enumerate((60, 140))]
    export_lerobot(trajs, tmp_path / "ds")
    stats = json.loads((tmp_path / "ds/meta/stats.json").read_text())
    actions = np.concatenate([t.actions for t in trajs]).astype(np.float64)
    np.testing.assert_allclose(stats["action"]["mean"], actions.mean(0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(stats["action"]["std"], actions.std(0), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(stats["action"]["min"], actions.min(0))
    np.testing.assert_array_equal(stats["action"]["max"], actions.max(0))
    assert stats["action"]["count"] == [200] and stats["index"]["max"] == [199.0]
    med = np.median(actions, axis=0)
    assert np.all(np.abs(np.asarray(stats["action"]["q50"]) - med) < 0.05)  # ~ per-episode median
    # Images: the first image repeated, so each episode's stats are those of that one image.
    px = np.concatenate([t.image.reshape(-1, 3) for t in trajs]).astype(np.float64) / 255
    w = np.array([60, 100])  # frames sampled per episode (lerobot's count: all up to 100)
    assert stats[CAM]["count"] == [160]
    mean = (np.stack([t.image.reshape(-1, 3).mean(0) / 255 for t in trajs]) * w[:, None]).sum(0)
    np.testing.assert_allclose(np.ravel(stats[CAM]["mean"]), mean / 160, atol=1e-12)
    np.testing.assert_array_equal(np.ravel(stats[CAM]["min"]), px.min(0))
    assert np.asarray(stats[CAM]["q99"]).shape == (3, 1, 1)


def test_stats_helpers_follow_lerobot_rules() -> None:
    assert len(sample_frame_indices(30)) == 30 and len(sample_frame_indices(200)) == 100
    assert len(sample_frame_indices(2000)) == int(2000**0.75)
    x = np.arange(30, dtype=np.float32)
    s = feature_stats(x)
    assert set(s) == set(STAT_KEYS) and s["q01"][0] == pytest.approx(-1e-10, abs=1e-15)
    assert s["q10"][0] == pytest.approx(2.001, abs=1e-3) and s["std"][0] == pytest.approx(x.std())
    big = np.zeros((3, 600, 450, 3), np.uint8)
    big[:, ::4, ::4] = 255  # only the pixels lerobot's 4x subsampling keeps
    assert np.ravel(image_stats(big)["mean"]).tolist() == [1.0, 1.0, 1.0]
    agg = aggregate_stats([feature_stats(x[:10]), feature_stats(x[10:])])
    np.testing.assert_allclose(agg["mean"], [x.mean()])
    np.testing.assert_allclose(agg["std"], [x.std()], rtol=1e-6)
    assert agg["count"].tolist() == [30] and agg["min"].tolist() == [0.0]


def test_file_roll_over_across_files_and_chunks(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    trajs = [_traj(rng, Embodiment.GRIPPER, (16, 16), i, n=20) for i in range(5)]
    s = export_lerobot(
        trajs,
        tmp_path / "ds",
        chunks_size=2,
        data_files_size_in_mb=1e-6,
        video_files_size_in_mb=1e-6,
    )
    assert (s.n_data_files, s.n_video_files) == (5, 5)
    root = tmp_path / "ds"
    assert (root / "data/chunk-002/file-000.parquet").is_file()
    assert (root / f"videos/{CAM}/chunk-001/file-001.mp4").is_file()
    eps = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    eps += [
        r
        for p in sorted(root.glob("meta/episodes/chunk-*/file-*.parquet"))[1:]
        for r in pq.read_table(p).to_pylist()
    ]
    assert [(e["data/chunk_index"], e["data/file_index"]) for e in eps] == [
        (0, 0),
        (0, 1),
        (1, 0),
        (1, 1),
        (2, 0),
    ]
    assert all(e[f"videos/{CAM}/from_timestamp"] == 0.0 for e in eps)
    for a, b in zip(trajs, import_lerobot(root, resample_to=None), strict=True):
        _assert_same(a, b)


def test_foreign_dataset_import_infers_and_resamples(tmp_path: Path) -> None:
    rng = np.random.default_rng(6)
    trajs = [_traj(rng, Embodiment.LEAP, (24, 32), i, n=50) for i in range(2)]
    export_lerobot(trajs, tmp_path / "ds", fps=10)
    _strip_meta(tmp_path / "ds")
    back = import_lerobot(tmp_path / "ds", resample_to=200)
    for a, b in zip(trajs, back, strict=True):
        assert b.embodiment is Embodiment.LEAP and b.source is Source.ROBOT and b.task is a.task
        assert b.n_steps == 200
        np.testing.assert_array_equal(b.actions[[0, -1]], a.actions[[0, -1]])
        mid = np.interp(100 / 199 * 49, np.arange(50), a.actions[:, 3])
        assert b.actions[100, 3] == pytest.approx(mid, abs=1e-6)
        np.testing.assert_array_equal(b.initial_state, a.initial_state)  # observation.state[0]
        np.testing.assert_array_equal(b.image, a.image)
        assert b.provenance["lerobot_length"] == 50 and b.provenance["lerobot_fps"] == 10
        assert b.provenance["lerobot_task"] == a.task.value
    again = import_lerobot(tmp_path / "ds", resample_to=None, task=Task.PUSH)
    assert [t.task for t in again] == [Task.PUSH, Task.PUSH] and again[0].n_steps == 50


def test_match_task_and_resample() -> None:
    assert match_task("pick up the cup") is Task.PICK
    assert match_task("Place the block in the pot.") is Task.PLACE
    assert match_task(" reach ") is Task.REACH and match_task("uncover the bowl") is Task.UNCOVER
    assert match_task("wipe the table") is None and match_task("") is None
    x = np.stack([np.linspace(0, 3, 4), np.linspace(1, -1, 4)], axis=1)
    np.testing.assert_allclose(
        resample_linear(x, 7),
        np.stack([np.linspace(0, 3, 7), np.linspace(1, -1, 7)], axis=1),
        atol=1e-7,
    )


@pytest.mark.real_data
def test_import_lerobot_example() -> None:
    root = _example_or_skip()
    data = pq.read_table(root / DATA0)
    act = np.asarray(data["action"].combine_chunks().flatten()).reshape(-1, 22)
    state = np.asarray(data["observation.state"].combine_chunks().flatten()).reshape(-1, 22)
    exact = import_lerobot(root, resample_to=None)
    assert len(exact) == 2
    assert [t.task for t in exact] == [Task.PICK, Task.PLACE]  # "pick up the cup", "place ..."
    with av.open(str(root / f"videos/{CAM}/chunk-000/file-000.mp4")) as c:
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    for e, t in enumerate(exact):
        assert t.embodiment is Embodiment.LEAP and t.n_steps == 30
        assert t.image.shape == (96, 96, 3) and t.image.dtype == np.uint8
        np.testing.assert_array_equal(t.image, frames[30 * e])
        np.testing.assert_array_equal(t.actions, act[30 * e : 30 * e + 30])
        np.testing.assert_array_equal(t.initial_state, state[30 * e])
    resampled = import_lerobot(root)
    for e, t in enumerate(resampled):
        assert t.n_steps == 200 and t.provenance["lerobot_length"] == 30
        expect = np.stack(
            [
                np.interp(np.linspace(0, 29, 200), np.arange(30), act[30 * e :][:30, d])
                for d in range(22)
            ],
            axis=1,
        )
        np.testing.assert_allclose(t.actions, expect, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(t.actions[[0, -1]], act[[30 * e, 30 * e + 29]])


@pytest.mark.real_data
def test_our_stats_reproduce_lerobot_example_stats() -> None:
    root = _example_or_skip()
    data = pq.read_table(root / DATA0)
    eps = pq.read_table(root / EPISODES0).to_pylist()
    reference = json.loads((root / "meta/stats.json").read_text())
    per_ep = []
    for ep in eps:
        rows = data.slice(ep["dataset_from_index"], ep["length"])
        st = {}
        for key in (
            "observation.state",
            "action",
            "timestamp",
            "frame_index",
            "episode_index",
            "index",
            "task_index",
        ):
            col = rows[key].combine_chunks()
            v = np.asarray(col.flatten() if pa.types.is_fixed_size_list(col.type) else col)
            st[key] = feature_stats(v.reshape(ep["length"], -1) if v.size > ep["length"] else v)
            for s in STAT_KEYS:
                np.testing.assert_allclose(
                    st[key][s], ep[f"stats/{key}/{s}"], rtol=0, atol=1e-5, err_msg=f"{key}/{s}"
                )
        per_ep.append(st)
    for key in per_ep[0]:
        agg = aggregate_stats([e[key] for e in per_ep])
        for s in STAT_KEYS:
            np.testing.assert_allclose(agg[s], reference[key][s], rtol=0, atol=1e-5)


@pytest.mark.real_data
def test_export_follows_example_conventions(tmp_path: Path) -> None:
    root = _example_or_skip()
    rng = np.random.default_rng(7)
    export_lerobot(
        [_traj(rng, Embodiment.LEAP, (96, 96), i, n=30) for i in range(2)], tmp_path / "ds"
    )
    ours = tmp_path / "ds"
    ref_info = json.loads((root / "meta/info.json").read_text())
    info = json.loads((ours / "meta/info.json").read_text())
    assert list(info) == list(ref_info)
    assert list(info["features"]) == list(ref_info["features"])
    for key, ft in ref_info["features"].items():
        assert set(info["features"][key]) == set(ft)
        assert (info["features"][key]["dtype"], info["features"][key]["shape"]) == (
            ft["dtype"],
            ft["shape"],
        )
    assert list(info["features"][CAM]["info"]) == list(ref_info["features"][CAM]["info"])
    for k in (
        "chunks_size",
        "data_files_size_in_mb",
        "video_files_size_in_mb",
        "data_path",
        "video_path",
        "codebase_version",
        "fps",
    ):
        assert info[k] == ref_info[k]
    for rel in (DATA0, EPISODES0, "meta/tasks.parquet"):
        ref_schema, schema = pq.read_schema(root / rel), pq.read_schema(ours / rel)
        shared = [n for n in schema.names if n in ref_schema.names]
        assert shared == ref_schema.names, rel  # every column, in lerobot's order
        for name in shared:
            assert schema.field(name).type == ref_schema.field(name).type, (rel, name)
    assert pq.read_schema(ours / EPISODES0).names[
        len(pq.read_schema(root / EPISODES0).names) :
    ] == [VIDEODEX_META]
    hf = json.loads(pq.read_schema(ours / DATA0).metadata[b"huggingface"])
    ref_hf = json.loads(pq.read_schema(root / DATA0).metadata[b"huggingface"])
    assert hf["info"] == ref_hf["info"] and set(hf) == set(ref_hf)
    pandas_meta = json.loads(pq.read_schema(ours / "meta/tasks.parquet").metadata[b"pandas"])
    ref_pandas = json.loads(pq.read_schema(root / "meta/tasks.parquet").metadata[b"pandas"])
    for k in ("index_columns", "column_indexes", "columns"):
        assert pandas_meta[k] == ref_pandas[k]
    stats = json.loads((ours / "meta/stats.json").read_text())
    ref_stats = json.loads((root / "meta/stats.json").read_text())
    assert set(stats) == set(ref_stats)
    for key in ref_stats:
        assert list(stats[key]) == list(ref_stats[key])
        for s in ref_stats[key]:
            assert np.shape(stats[key][s]) == np.shape(ref_stats[key][s]), (key, s)


def test_mixed_embodiments_fail_and_leave_nothing(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    trajs = [
        _traj(rng, Embodiment.LEAP, (16, 16), 0, n=10),
        _traj(rng, Embodiment.GRIPPER, (16, 16), 1, n=10),
    ]
    with pytest.raises(LeRobotExportError, match="embodiment gripper differs"):
        export_lerobot(trajs, tmp_path / "ds")
    assert list(tmp_path.iterdir()) == []  # no out_dir, no temporary folder


def test_mismatched_images_are_refused(tmp_path: Path) -> None:
    rng = np.random.default_rng(9)
    trajs = [_traj(rng, Embodiment.LEAP, (16, 16), i, n=10) for i in range(2)]
    with pytest.raises(LeRobotExportError, match="image shape"):
        export_lerobot([trajs[0], _traj(rng, Embodiment.LEAP, (16, 20), 1, n=10)], tmp_path / "a")
    seqs = [np.repeat(t.image[None], 10, 0) for t in trajs]
    seqs[1] = 255 - seqs[1]
    with pytest.raises(LeRobotExportError, match="images\\[0\\] differs"):
        export_lerobot(trajs, tmp_path / "b", images=seqs)
    with pytest.raises(LeRobotExportError, match="number of sequences"):
        export_lerobot(trajs, tmp_path / "c", images=seqs[:1])
    with pytest.raises(LeRobotExportError, match="no trajectories"):
        export_lerobot([], tmp_path / "d")
    assert list(tmp_path.iterdir()) == []


def test_existing_out_dir_needs_overwrite(tmp_path: Path) -> None:
    rng = np.random.default_rng(10)
    out = tmp_path / "ds"
    out.mkdir()
    (out / "precious.txt").write_text("keep")
    trajs = [_traj(rng, Embodiment.GRIPPER, (16, 16), 0, n=10)]
    with pytest.raises(LeRobotExportError, match="exists and is not empty"):
        export_lerobot(trajs, out)
    assert (out / "precious.txt").read_text() == "keep"
    export_lerobot(trajs, out, overwrite=True)
    assert not (out / "precious.txt").exists() and (out / "meta/info.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]
    empty = tmp_path / "empty"
    empty.mkdir()
    export_lerobot(trajs, empty)  # an empty folder is fine without overwrite
    _assert_same(trajs[0], import_lerobot(empty, resample_to=None)[0])


def test_import_errors_name_the_file(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    export_lerobot([_traj(rng, Embodiment.LEAP, (16, 16), 0, n=10)], tmp_path / "ds")
    root = tmp_path / "ds"
    with pytest.raises(LeRobotFormatError, match=r"info.json: missing"):
        import_lerobot(tmp_path / "nowhere")
    bad = tmp_path / "old"
    shutil.copytree(root, bad)
    info = json.loads((bad / "meta/info.json").read_text())
    (bad / "meta/info.json").write_text(json.dumps(info | {"codebase_version": "v2.1"}))
    with pytest.raises(LeRobotFormatError, match=r"codebase_version is 'v2.1'"):
        import_lerobot(bad)
    (root / "meta/tasks.parquet").rename(tmp_path / "tasks.parquet")
    with pytest.raises(LeRobotFormatError, match=r"tasks.parquet: missing"):
        import_lerobot(root)
    (tmp_path / "tasks.parquet").rename(root / "meta/tasks.parquet")
    table = pq.read_table(root / EPISODES0)
    pq.write_table(table.drop_columns(["length"]), root / EPISODES0)
    with pytest.raises(
        LeRobotFormatError, match=r"file-000.parquet: missing column\(s\) \['length'\]"
    ):
        import_lerobot(root)


def test_bad_action_dimension_and_unknown_task(tmp_path: Path) -> None:
    rng = np.random.default_rng(12)
    export_lerobot([_traj(rng, Embodiment.LEAP, (16, 16), 0, n=10)], tmp_path / "ds")
    root = tmp_path / "ds"
    with pytest.raises(LeRobotFormatError, match="embodiment gripper needs 7"):
        import_lerobot(root, embodiment=Embodiment.GRIPPER)
    _strip_meta(root)
    info = json.loads((root / "meta/info.json").read_text())
    info["features"]["action"]["shape"] = [10]
    (root / "meta/info.json").write_text(json.dumps(info))
    data = pq.read_table(root / DATA0)
    act = pa.FixedSizeListArray.from_arrays(pa.array(np.zeros(100, np.float32)), 10)
    pq.write_table(
        data.set_column(data.schema.get_field_index("action"), "action", act), root / DATA0
    )
    with pytest.raises(LeRobotFormatError, match=r"action has 10 dims.*22 \(leap\), 7 \(gripper\)"):
        import_lerobot(root)
    other = tmp_path / "other"
    export_lerobot([_traj(rng, Embodiment.LEAP, (16, 16), 0, n=10)], other)
    _strip_meta(other)
    pq.write_table(
        pa.table({"task_index": [0], "task": ["wipe the table"]}), other / "meta/tasks.parquet"
    )
    with pytest.raises(LeRobotFormatError, match=r"'wipe the table'.*pass task="):
        import_lerobot(other)
    assert import_lerobot(other, task=Task.PUSH)[0].task is Task.PUSH


def test_fallback_codec_round_trips_within_tolerance(tmp_path: Path) -> None:
    rng = np.random.default_rng(13)
    trajs = [_traj(rng, Embodiment.LEAP, (33, 47), i, n=12) for i in range(2)]
    s = export_lerobot(trajs, tmp_path / "ds", video_codec="libx264")
    assert (s.video_codec, s.video_pix_fmt) == ("h264", "yuv444p")
    for a, b in zip(trajs, import_lerobot(tmp_path / "ds", resample_to=None), strict=True):
        np.testing.assert_array_equal(a.actions, b.actions)
        assert np.abs(a.image.astype(int) - b.image).max() <= 3  # RGB -> YUV 4:4:4 rounding only
    with pytest.raises(LeRobotError, match="not one of"):
        export_lerobot(trajs, tmp_path / "other", video_codec="mjpeg")


def test_non_json_provenance_is_refused(tmp_path: Path) -> None:
    rng = np.random.default_rng(14)
    good = _traj(rng, Embodiment.GRIPPER, (16, 16), 0, n=10)
    good.provenance["np_scalar"] = np.float32(0.5)  # numpy scalars become plain numbers
    bad = _traj(rng, Embodiment.GRIPPER, (16, 16), 1, n=10)
    bad.provenance["array"] = np.zeros(3)
    with pytest.raises(LeRobotExportError, match=r"ep-1: provenance value .* ndarray"):
        export_lerobot([good, bad], tmp_path / "ds")
    assert list(tmp_path.iterdir()) == []
    export_lerobot([good], tmp_path / "ds")
    assert import_lerobot(tmp_path / "ds", resample_to=None)[0].provenance["np_scalar"] == 0.5
