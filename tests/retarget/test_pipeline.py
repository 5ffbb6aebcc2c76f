"""The per-clip pipeline and the batch job on a small synthetic EPIC-layout corpus."""

import dataclasses
import json
import shutil

import numpy as np
import pytest

from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import N_STEPS, Embodiment, Source, Task
from videodex.geometry.gravity import estimate_gravity
from videodex.geometry.intrinsics import gopro_default
from videodex.geometry.signal import resample_rbf
from videodex.perception.filters import TrackConfig
from videodex.retarget import hand as hand_retarget
from videodex.retarget.pipeline import JobError, read_log, retarget, select_clips
from videodex.retarget.pipeline_clip import (
    ClipPipelineConfig,
    FailReason,
    first_image,
    process_clip,
)
from videodex.retarget.pipeline_wrist import CameraMotion
from videodex.retarget.wrist import WristConfig, retarget_wrist
from videodex.synth.epic_demo import make_demo_corpus
from videodex.video.decode import DecodeConfig, read_clip

FAST = ClipPipelineConfig(
    detector="synthetic", camera="static", gravity="fixed", wrist=WristConfig(anchor="paper-fit")
)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return make_demo_corpus(
        tmp_path_factory.mktemp("corpus"), n_clips=3, seed=1, fps=15, action_s=1.5
    )


@pytest.fixture(scope="module")
def clips(corpus):
    return select_clips(corpus.videos, corpus.annotations, "pick")


def test_corpus_clips_are_found_in_the_epic_layout(corpus, clips):
    assert [c.clip_id for c in clips] == ["P90_00_0", "P90_01_0", "P90_02_0"]
    assert all(c.task is Task.PICK and c.video.name == f"{c.video_id}.MP4" for c in clips)
    assert clips[0].start == pytest.approx(corpus.starts["P90_00"], abs=0.01)


def test_episode_equals_the_stages_called_by_hand(corpus, clips):
    """The pipeline wires decode -> detect -> wrist -> hand exactly as the stages compose."""
    cfg = dataclasses.replace(FAST, track=TrackConfig(cutoff_hz=None),
                              decode=DecodeConfig(pre_roll_s=1.0, fps=None, width=None))  # fmt: skip
    clip = clips[0]
    res = process_clip(clip, cfg)
    assert res.ok, res.message
    traj = res.trajectory
    assert traj.wrist.shape == (N_STEPS, 6) and traj.hand.shape == (N_STEPS, 16)
    assert traj.source is Source.HUMAN and traj.task is Task.PICK
    assert traj.provenance["clip"]["clip_id"] == clip.clip_id
    # the same numbers from the ground truth of the action frames, stage by stage
    gt = np.load(clip.video.with_name(clip.video_id + ".keypoints.npz"))
    frames = read_clip(clip.video, clip.start, clip.stop, cfg.decode)
    idx = frames.indices[frames.action]
    times = frames.times[frames.action]
    k2 = gt["keypoints_2d"][idx].astype(np.float32)
    k3 = gt["keypoints_3d"][idx].astype(np.float32)
    wrist = retarget_wrist(
        k2, k3, gopro_default(320, 180), estimate_gravity("fixed"), times, config=cfg.wrist
    )
    np.testing.assert_allclose(traj.wrist, wrist.wrist, atol=1e-4)
    q = hand_retarget.retarget(k3, "leap", invalid="interpolate").q
    np.testing.assert_allclose(traj.hand, resample_rbf(q, N_STEPS, times=times), atol=1e-3)
    np.testing.assert_array_equal(traj.image, first_image(frames.first_image, (128, 128)))
    assert res.stats["hand_detected"] == 1.0 and res.stats["pnp_error_px"] < 3.0


def test_gripper_episode_and_surface_gravity(corpus, clips):
    cfg = dataclasses.replace(FAST, robot="gripper", gravity="surface")
    res = process_clip(clips[1], cfg)
    assert res.ok, res.message
    h = res.trajectory.hand
    assert h.shape == (N_STEPS, 1) and h.min() >= 0 and h.max() <= 1
    # the depth sidecar gives the first camera's true tilt (the demo camera looks 35 deg down)
    true_up = corpus.clips["P90_01"].T_world_cam[15][:3, :3].T @ [0, 0, 1]  # 1 s pre-roll
    tilt = np.degrees(np.arccos(np.clip(-true_up[1], -1, 1)))
    assert res.stats["gravity_tilt_deg"] == pytest.approx(tilt, abs=3.0)


@pytest.mark.slow
def test_odometry_camera_track_runs_on_the_textured_room(clips):
    res = process_clip(clips[2], dataclasses.replace(FAST, camera=CameraMotion.ODOMETRY))
    assert res.ok or res.reason in (FailReason.TRACKING_LOST, FailReason.PNP_FAILED), res.message
    assert res.stats["camera_s"] > 0
    if res.ok:
        assert 0 < res.stats["camera_tracked"] <= 1


def test_bad_inputs_fail_with_reasons(corpus, clips, tmp_path):
    clip = clips[0]
    missing = dataclasses.replace(clip, video=None)
    assert process_clip(missing, FAST).reason is FailReason.VIDEO_NOT_FOUND
    cut = tmp_path / "cut.MP4"
    cut.write_bytes(clip.video.read_bytes()[:4000])
    r = process_clip(clip.with_video(cut), FAST)
    assert r.reason is FailReason.TRUNCATED_VIDEO and "cut.MP4" in r.message
    junk = tmp_path / "junk.MP4"
    junk.write_bytes(bytes(range(256)) * 40)
    assert process_clip(clip.with_video(junk), FAST).reason is FailReason.UNREADABLE_VIDEO
    late = dataclasses.replace(clip, start=50.0, stop=51.0)
    assert process_clip(late, FAST).reason is FailReason.CLIP_OUT_OF_RANGE
    # a video without ground truth beside it: the synthetic detector cannot run
    shutil.copy(clip.video, tmp_path / "nogt.MP4")
    r = process_clip(clip.with_video(tmp_path / "nogt.MP4"), FAST)
    assert r.reason is FailReason.DETECTOR_FAILED and "no synthetic ground truth" in r.message
    # ground truth with the hand out of view almost always: no hand
    gt = dict(np.load(clip.video.with_name(clip.video_id + ".keypoints.npz")))
    gt["valid"][:] = False
    gt["valid"][::5] = True
    shutil.copy(clip.video, tmp_path / "rare.MP4")
    np.savez(tmp_path / "rare.keypoints.npz", **gt)
    r = process_clip(clip.with_video(tmp_path / "rare.MP4"), FAST)
    assert r.reason is FailReason.NO_HAND and "hand found in 2" in r.message
    # IMU gravity on a video without GoPro telemetry
    r = process_clip(clip, dataclasses.replace(FAST, gravity="imu"))
    assert r.reason is FailReason.GRAVITY_FAILED and "telemetry" in r.message


def test_job_goes_on_past_bad_clips_and_resumes(corpus, tmp_path):
    videos = tmp_path / "videos"
    shutil.copytree(corpus.videos, videos)
    broken = videos / "P90" / "videos" / "P90_01.MP4"
    broken.write_bytes(broken.read_bytes()[:5000])  # truncated copy
    (videos / "P90" / "videos" / "P90_02.MP4").unlink()  # missing video
    out = tmp_path / "ds"
    s = retarget(videos, corpus.annotations, "pick", "leap", out, workers=1, config=FAST,
                 progress=False)  # fmt: skip
    assert (s.selected, s.ok, s.failed) == (3, 1, 2)
    assert s.reasons == {"truncated_video": 1, "video_not_found": 1}
    store = TrajectoryStore(out)
    assert store.episode_ids == ["P90_00_0"] and store.info.embodiment is Embodiment.LEAP
    log = read_log(out)
    assert log["P90_01_0"]["status"] == "failed" and "P90_01.MP4" in log["P90_01_0"]["message"]
    report = (out / "report.md").read_text()
    assert "truncated_video" in report and "video_not_found" in report
    assert (out / "report.png").stat().st_size > 1000
    assert json.loads((out / "retarget_config.json").read_text())["detector"] == "synthetic"
    # rerun: nothing to do (ok stored, failures logged); with retry, the repaired video works
    s2 = retarget(videos, corpus.annotations, "pick", "leap", out, workers=1, config=FAST,
                  progress=False, report=False)  # fmt: skip
    assert s2.processed == 0 and s2.ok == 1 and s2.skipped == 3
    shutil.copy(corpus.videos / "P90" / "videos" / "P90_01.MP4", broken)
    s3 = retarget(videos, corpus.annotations, "pick", "leap", out, workers=1, config=FAST,
                  progress=False, report=False, retry_failed=True)  # fmt: skip
    assert s3.processed == 2 and s3.ok == 2 and s3.reasons == {"video_not_found": 1}
    assert sorted(TrajectoryStore(out).episode_ids) == ["P90_00_0", "P90_01_0"]


def test_job_refuses_other_settings_and_missing_ray(corpus, tmp_path):
    out = tmp_path / "ds"
    retarget(corpus.videos, corpus.annotations, "pick", "leap", out, workers=1, config=FAST,
             limit=1, progress=False, report=False)  # fmt: skip
    with pytest.raises(JobError, match="made with other settings"):
        retarget(corpus.videos, corpus.annotations, "pick", "gripper", out, workers=1,
                 config=FAST, limit=1, progress=False)  # fmt: skip
    # ray is not installed here: the engine says so clearly
    try:
        import ray  # noqa: F401
    except ImportError:
        with pytest.raises(JobError, match="engine 'ray' needs the `ray` package"):
            retarget(corpus.videos, corpus.annotations, "pick", "leap", tmp_path / "r",
                     engine="ray", config=FAST, progress=False)  # fmt: skip
