"""The corpus folder: the pipeline's CSV reader and lookup, resume, settings clash, CLI."""

import numpy as np
import pytest

from videodex.data.trajectory import Task
from videodex.retarget.pipeline import select_clips
from videodex.synth import SynthConfig as _Cfg
from videodex.synth import SynthError, render_corpus
from videodex.synth.config import SYNTH_TASKS
from videodex.synth.corpus import gt_path, load_ground_truth, video_path
from videodex.synth.epic_csv import segment_row
from videodex.video.epic import SEGMENT_HEADER
from videodex.video.tasks import load_task_clips

SHORT = _Cfg(action_s=1.0, pre_roll_s=0.5, post_s=0.1)  # as in conftest.py


def test_csv_parses_with_the_pipelines_reader(short_corpus):
    c = short_corpus
    clips = select_clips(c.videos, c.annotations, "pick")
    assert [x.clip_id for x in clips] == ["P80_0000_0", "P80_0001_0"]
    for clip in clips:
        assert clip.video is not None and clip.video.is_file() and clip.task is Task.PICK
        gt = load_ground_truth(clip.video)
        assert clip.start == pytest.approx(SHORT.pre_roll_s, abs=0.01)
        assert clip.stop == pytest.approx(SHORT.pre_roll_s + SHORT.action_s, abs=0.01)
        assert gt["meta"]["first_action"] == round(SHORT.pre_roll_s * SHORT.fps)
    assert select_clips(c.videos, c.annotations, "open") == []


def test_every_task_row_maps_to_its_task(tmp_path):
    rows = [segment_row(f"P{80 + i}_0000", t, 1.0, 4.0, 15) for i, t in enumerate(SYNTH_TASKS)]
    path = tmp_path / "ann.csv"
    path.write_text("\n".join([SEGMENT_HEADER, *rows]) + "\n")
    for t in SYNTH_TASKS:
        got = load_task_clips(path, t)
        assert [c.video_id[:3] for c in got] == [f"P{80 + SYNTH_TASKS.index(t)}"], t


def test_resume_skips_finished_clips_and_redoes_a_killed_one(short_corpus, tmp_path):
    out = short_corpus.out
    first = video_path(out, "pick", 1)
    kp = first.with_name(first.stem + ".keypoints.npz").read_bytes()
    gt_path(first).unlink()  # as if the run died before the clip's last file
    s = render_corpus("pick", 3, 0, out, SHORT, progress=False)
    assert (s.rendered, s.skipped) == (2, 1) and len(s.clips) == 3
    assert first.with_name(first.stem + ".keypoints.npz").read_bytes() == kp  # same draw
    assert len(s.annotations.read_text().strip().splitlines()) == 4
    s2 = render_corpus("pick", 3, 0, out, SHORT, progress=False)
    assert (s2.rendered, s2.skipped) == (0, 3)
    with pytest.raises(SynthError, match="other settings"):
        render_corpus("pick", 1, 0, out, progress=False)
    assert not list(out.rglob(".*tmp*"))


def test_ground_truth_contents(short_corpus):
    gt = load_ground_truth(video_path(short_corpus.out, "pick", 0))
    t = len(gt["times"])
    assert gt["keypoints_2d"].shape == (t, 21, 2) and gt["T_world_wrist"].shape == (t, 4, 4)
    assert gt["segmentation"].shape[0] == t and gt["segmentation"].dtype == np.uint8
    np.testing.assert_allclose(np.linalg.norm(gt["up_cam"], axis=1), 1.0, atol=1e-9)
    pitch = np.degrees(gt["gravity_roll"])  # the paper's roll is the camera's down-tilt
    assert np.all((pitch > 10) & (pitch < 50)), pitch.min()
    assert gt["meta"]["task"] == "pick" and 0.18 <= gt["meta"]["person"]["hand_length"] <= 0.2


def test_cli(tmp_path):
    from typer.testing import CliRunner

    from videodex.cli import app

    r = CliRunner().invoke(app, ["synth", "--task", "push", "--clips", "1", "--out",
                                 str(tmp_path / "c"), "--action-s", "1", "--pre-roll-s", "0.5"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "clips/s" in r.output and "frames/s" in r.output
    r = CliRunner().invoke(app, ["synth", "--task", "reach", "--clips", "1", "--out",
                                 str(tmp_path / "d")])  # fmt: skip
    assert r.exit_code == 2 and "renderer covers" in r.output


def _rows(path) -> list[str]:
    return path.read_text().strip().splitlines()[1:]


def test_another_seed_is_refused_and_a_rerun_never_shrinks_the_csv(tmp_path):
    """Issue 17: `--clips 2 --seed 5` on a seed-0 corpus reused its clips and kept 2 rows."""
    import json

    out = tmp_path / "c"
    s = render_corpus("pick", 3, 0, out, SHORT, progress=False)
    ann = _rows(s.annotations)
    assert len(ann) == 3 and json.loads((out / "synth_config.json").read_text())["seed"] == 0
    with pytest.raises(SynthError, match=r"seed 0, this run asks for seed 5"):
        render_corpus("pick", 2, 5, out, SHORT, progress=False)
    s = render_corpus("pick", 2, 0, out, SHORT, progress=False)  # same config, fewer clips
    assert (s.rendered, s.skipped, len(s.clips)) == (0, 2, 3)
    assert _rows(s.annotations) == ann and len(_rows(out / "annotations" / "pick.csv")) == 3
    # a corpus saved before the seed was stored: its clips' meta tells their seed
    cfg = json.loads((out / "synth_config.json").read_text())
    del cfg["seed"]
    (out / "synth_config.json").write_text(json.dumps(cfg))
    with pytest.raises(SynthError, match=r"seed 0, this run asks for seed 5"):
        render_corpus("pick", 3, 5, out, SHORT, progress=False)
    s = render_corpus("pick", 3, 0, out, SHORT, progress=False)  # resumes, and records the seed
    assert s.skipped == 3 and json.loads((out / "synth_config.json").read_text())["seed"] == 0


@pytest.mark.slow
def test_sigterm_stops_the_render_pool_writes_the_csv_and_resumes(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    out = tmp_path / "c"
    code = (
        "from videodex.synth import SynthConfig, render_corpus\n"
        "if __name__ == '__main__':\n"
        f"    render_corpus('pick', 8, 0, {str(out)!r}, SynthConfig(action_s=1.0, pre_roll_s=0.5, "
        "post_s=0.1), workers=2, progress=False)\n"
    )
    with open(tmp_path / "err.txt", "w") as err:  # a file: leaked workers would hold a pipe
        proc = subprocess.Popen([sys.executable, "-c", code], stderr=err)

    def children() -> list[int]:
        kids = []
        for d in Path("/proc").glob("[0-9]*"):
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == proc.pid:
                    kids.append(int(d.name))
            except (OSError, ValueError, IndexError):
                pass
        return kids

    def alive(pid: int) -> bool:
        try:
            return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
        except OSError:
            return False

    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while not list(out.rglob("*.gt.npz")) and time.monotonic() < deadline:
            workers = sorted(set(workers) | set(children()))
            time.sleep(0.02)
        assert proc.poll() is None, (tmp_path / "err.txt").read_text()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 143, (tmp_path / "err.txt").read_text()
        assert "stopped by SIGTERM" in (tmp_path / "err.txt").read_text()
        deadline = time.monotonic() + 5
        while any(alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(workers) >= 2 and not [p for p in workers if alive(p)], "workers leaked"
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        for p in workers:
            if alive(p):  # a failed run must not leave them behind
                os.kill(p, signal.SIGKILL)
    done = sorted(p.name for p in out.rglob("*.gt.npz"))
    assert 1 <= len(done) and len(_rows(out / "annotations" / "pick.csv")) == len(done)
    s = render_corpus("pick", 8, 0, out, SHORT, progress=False)
    assert s.skipped == len(done) and len(_rows(s.annotations)) == 8
