"""`videodex clips / detect / retarget` through typer, on generated inputs."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from videodex.cli import common
from videodex.cli import video as cli_video
from videodex.data.store import TrajectoryStore
from videodex.perception import synthetic
from videodex.synth.epic_demo import make_demo_corpus
from videodex.video.testvideo import write_coded_video

app = common.app()  # the CLI's error handler
for _cmd in (cli_video.clips, cli_video.detect, cli_video.retarget):
    app.command()(_cmd)
runner = CliRunner()
EPIC = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "epic"


def test_clips_prints_segments_and_histogram(tmp_path):
    header = ("narration_id,participant_id,video_id,narration_timestamp,start_timestamp,"
              "stop_timestamp,start_frame,stop_frame,narration,verb,verb_class,noun,noun_class,"
              "all_nouns,all_noun_classes")  # fmt: skip
    rows = [
        "P01_1_0,P01,P01_1,00:00:01.00,00:00:01.00,00:00:02.50,1,2,take cup,take,0,cup,13,[],[13]",
        "P01_1_1,P01,P01_1,00:00:03.00,00:00:03.00,00:00:09.00,1,2,take pan,take,0,pan,5,[],[5]",
        "P01_1_2,P01,P01_1,00:00:10.00,00:00:10.00,00:00:11.00,1,2,open tap,open,3,tap,0,[],[0]",
    ]
    csv = tmp_path / "a.csv"
    csv.write_text("\n".join([header, *rows]) + "\n")
    res = runner.invoke(app, ["clips", "--annotations", str(csv), "--task", "pick"])
    assert res.exit_code == 0, res.output
    assert res.output.startswith("2 segments for task pick")
    assert "[   1,    2) s" in res.output and "[   5,   10) s" in res.output
    res = runner.invoke(app, ["clips", "--annotations", str(csv), "--json"])
    d = json.loads(res.output)
    assert d["segments"] == 3 and d["per_task"]["pick"] == 2 and d["per_task"]["open"] == 0
    res = runner.invoke(app, ["clips", "--annotations", str(tmp_path / "none.csv")])
    assert res.exit_code == 2 and "no such annotation file" in res.output


@pytest.mark.real_data
@pytest.mark.skipif(not (EPIC / "EPIC_100_validation.csv").is_file(), reason=f"no {EPIC}")
def test_clips_on_the_real_annotations():
    res = runner.invoke(app, ["clips", "--annotations", str(EPIC / "EPIC_100_validation.csv"),
                              "--task", "open"])  # fmt: skip
    assert res.exit_code == 0 and res.output.startswith("559 segments for task open")


def test_detect_command(tmp_path):
    video = write_coded_video(tmp_path / "v.mp4", 20, fps=20, width=160, height=96)
    k2 = np.tile(np.linspace(20, 120, 21)[:, None], (20, 1, 2))
    k3 = np.tile(np.linspace(0, 0.1, 63).reshape(21, 3), (20, 1, 1))
    synthetic.write_ground_truth(synthetic.ground_truth_path(video), k2, k3, np.ones(20, bool))
    res = runner.invoke(app, ["detect", str(video), "--out", str(tmp_path / "h.npz"),
                              "--render", str(tmp_path / "o.mp4"), "--detector", "synthetic"])  # fmt: skip
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert d["frames"] == 20 and d["detected"] == 1.0 and (tmp_path / "o.mp4").exists()
    res = runner.invoke(app, ["detect", str(tmp_path / "nope.mp4"), "--out", "x.npz",
                              "--detector", "synthetic"])  # fmt: skip
    assert res.exit_code == 2 and "no such file" in res.output


@pytest.mark.slow
def test_retarget_command_end_to_end(tmp_path):
    corpus = make_demo_corpus(
        tmp_path / "c", n_clips=2, seed=3, fps=15, action_s=1.0, pre_roll_s=0.5
    )
    args = ["retarget", "--videos", str(corpus.videos), "--annotations", str(corpus.annotations),
            "--task", "pick", "--out", str(tmp_path / "ds"), "--robot", "gripper",
            "--gravity", "fixed", "--camera", "static", "--detector", "synthetic",
            "--anchor", "paper-fit", "--workers", "1"]  # fmt: skip
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    d = json.loads(res.output[res.output.rindex('{"dataset"') :])  # after the progress bar
    assert d["ok"] == 2 and d["failed"] == 0 and Path(d["report"]).exists()
    assert TrajectoryStore(tmp_path / "ds").info.embodiment.value == "gripper"
    # --transfer grasp: the gripper's TCP goes where the person held the object
    grasp_args = [*args]
    grasp_args[grasp_args.index("--out") + 1] = str(tmp_path / "ds-grasp")
    res = runner.invoke(app, [*grasp_args, "--transfer", "grasp"])
    assert res.exit_code == 0, res.output
    wrist_ep = TrajectoryStore(tmp_path / "ds").read(0, with_image=False)
    grasp_ep = TrajectoryStore(tmp_path / "ds-grasp").read(0, with_image=False)
    assert grasp_ep.provenance["pipeline"]["transfer"] == "grasp"
    assert grasp_ep.provenance["wrist"]["human_grasp_point"] is not None
    assert not np.allclose(grasp_ep.wrist, wrist_ep.wrist)
    res = runner.invoke(app, [*grasp_args, "--transfer", "elbow"])
    assert res.exit_code == 2
    res = runner.invoke(app, [*args[:-2], "--engine", "ray"])
    try:
        import ray  # noqa: F401
    except ImportError:
        assert res.exit_code == 2 and "needs the `ray` package" in res.output
