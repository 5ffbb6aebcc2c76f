"""The error contract of every command: bad input gives exit 2 and one line naming the input and
the reason, never a traceback (`videodex.cli.common.Group`). In-process, on tiny fixtures."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from videodex.cli import app
from videodex.data import toy
from videodex.data.stats import NormStats
from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import Embodiment, Source
from videodex.lerobot import export_lerobot
from videodex.policy import checkpoint
from videodex.policy.config import PolicyConfig, TrainConfig
from videodex.policy.encoders import build_encoder
from videodex.policy.networks import TrajectoryPolicy
from videodex.video.images import write_image

runner = CliRunner()
EPIC_HEADER = (
    "narration_id,participant_id,video_id,narration_timestamp,start_timestamp,stop_timestamp,"
    "start_frame,stop_frame,narration,verb,verb_class,noun,noun_class,all_nouns,all_noun_classes"
)
ROW = (
    "P01_01_0,P01,P01_01,00:00:01.00,{start},00:00:03.00,60,180,{verb} cup,{verb},{vc},cup,1,[],[1]"
)


def _ckpt(path: Path, emb: Embodiment, tasks=("pick",), nan: bool = False) -> Path:
    """A tiny-encoder policy checkpoint (what `train` writes, without the training)."""
    torch.manual_seed(0)
    cfg = PolicyConfig(hand_dim=emb.hand_dim, encoder="tiny", n_basis=4, hidden=8, image_size=32)
    enc = build_encoder("tiny")
    model = TrajectoryPolicy(enc, cfg)
    if nan:
        with torch.no_grad():
            next(model.parameters()).fill_(float("nan"))
    d = emb.action_dim
    z = np.zeros(d, np.float32)
    return checkpoint.save(path, model=model, policy_cfg=cfg, stats=NormStats(z, z + 1, z, z, 1),
                           train_cfg=TrainConfig(finetune_steps=1, device="cpu"),
                           encoder_identity=enc.identity.to_dict(), embodiment=emb.value,
                           tasks=tasks)  # fmt: skip


@pytest.fixture(scope="module")
def w(tmp_path_factory) -> dict[str, str]:
    """Every bad (and good) input of the table, by name."""
    root = tmp_path_factory.mktemp("bad")
    f: dict[str, Path] = {"missing": root / "missing.pt", "empty": root / "empty"}
    f["empty"].mkdir()
    f["out"] = root / "out"  # where the commands' outputs would go
    f["file"] = root / "a_file.txt"
    f["file"].write_text("not what you think")
    f["ckpt"] = _ckpt(root / "leap.pt", Embodiment.LEAP)
    f["ckpt_gripper"] = _ckpt(root / "gripper.pt", Embodiment.GRIPPER)
    f["ckpt_nan"] = _ckpt(root / "nan.pt", Embodiment.LEAP, nan=True)
    f["ckpt_trunc"] = root / "trunc.pt"
    f["ckpt_trunc"].write_bytes(f["ckpt"].read_bytes()[:4000])
    f["ds"] = root / "robot_ds"
    toy.generate(str(f["ds"]), 2, source=Source.ROBOT, size=32)
    f["ds_human"] = root / "human_ds"
    toy.generate(str(f["ds_human"]), 2, source=Source.HUMAN, size=32)
    f["ds_nan"], f["ds_trunc"] = root / "nan_ds", root / "trunc_ds"
    for d in (f["ds_nan"], f["ds_trunc"]):
        shutil.copytree(f["ds"], d)
    wrist = f["ds"] / "shards" / "000000" / "wrist.npy"
    np.save(f["ds_nan"] / "shards" / "000000" / "wrist.npy", np.full_like(np.load(wrist), np.nan))
    (f["ds_trunc"] / "shards" / "000000" / "wrist.npy").write_bytes(wrist.read_bytes()[:200])
    f["image"] = root / "first.png"
    write_image(f["image"], np.zeros((32, 32, 3), np.uint8))
    ok_row = ROW.format(start="00:00:01.00", verb="take", vc=0)
    for name, body in {
        "csv_trunc": f"{ok_row}\nP01_01_1,P01,P01_01,00:00:01.00",
        "csv_neg": ROW.format(start="-00:00:01.00", verb="take", vc=0),
        "csv_dup": f"{ok_row}\n{ok_row}",
        "csv_verb": ROW.format(start="00:00:01.00", verb="grab", vc=999),
    }.items():
        f[name] = root / f"{name}.csv"
        f[name].write_text(f"{EPIC_HEADER}\n{body}\n")
    f["lerobot_broken"] = root / "lerobot"  # a LeRobot v3.0 export, its data parquet cut short
    export_lerobot(TrajectoryStore(f["ds"]), f["lerobot_broken"])
    data = f["lerobot_broken"] / "data" / "chunk-000" / "file-000.parquet"
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    return {k: str(v) for k, v in f.items()}


# (id, argv, exit code, what the error line must name: the input and the reason)
BAD = [
    # missing files
    ("predict-missing", "predict {missing} {image}", 2, ["{missing}", "no such checkpoint"]),
    ("sim-eval-missing", "sim eval {missing} --task pick", 2, ["{missing}", "no such"]),
    (
        "closed-loop-missing",
        "sim closed-loop-report {missing} --task pick --out {out}/cl",
        2,
        ["{missing}", "no such"],
    ),
    ("deploy-missing", "deploy {missing}", 2, ["{missing}", "no such checkpoint"]),
    ("info-missing", "data info {missing}", 2, ["{missing}", "not a videodex dataset"]),
    ("clips-missing", "clips --annotations {missing}", 2, ["{missing}", "no such annotation"]),
    ("detect-missing", "detect {missing} --out {out}/h.npz", 2, ["{missing}", "no such file"]),
    ("hand-missing", "retarget-hand {missing} --out {out}/q.npy", 2, ["{missing}", "no such"]),
    (
        "retarget-missing",
        "retarget --videos {empty} --annotations {missing} --task pick --out {out}/rt",
        2,
        ["{missing}", "no such annotation"],
    ),
    (
        "visual-missing",
        "pretrain-visual --clips-csv {missing} --out {out}/pv",
        2,
        ["{missing}", "no such"],
    ),
    ("localise-missing", "localise-visual {missing} --out {out}/lv", 2, ["{missing}", "no such"]),
    (
        "teleop-missing",
        "teleop --source {missing} --backend dry-run --out {out}/tele",
        2,
        ["{missing}", "no such file"],
    ),
    # wrong file type
    ("predict-text-ckpt", "predict {file} {image}", 2, ["{file}", "not a torch checkpoint file"]),
    ("predict-text-image", "predict {ckpt} {file}", 2, ["{file}", "not a decodable image"]),
    ("sim-eval-text", "sim eval {file} --task pick", 2, ["{file}", "checkpoint"]),
    ("hand-text", "retarget-hand {file} --out {out}/q.npy", 2, ["{file}", "expected a .npy"]),
    ("info-file", "data info {file}", 2, ["{file}", "not a videodex dataset"]),
    (
        "import-broken-parquet",
        "data import-lerobot {lerobot_broken} {out}/imp",
        2,
        ["{lerobot_broken}/data/chunk-000/file-000.parquet", "unreadable parquet"],
    ),
    # a truncated checkpoint, shard or CSV; NaN weights / shards / state
    ("predict-trunc", "predict {ckpt_trunc} {image}", 2, ["{ckpt_trunc}", "truncated or damaged"]),
    (
        "sim-eval-trunc",
        "sim eval {ckpt_trunc} --task pick",
        2,
        ["{ckpt_trunc}", "truncated or damaged"],
    ),
    ("deploy-trunc", "deploy {ckpt_trunc} --backend dry-run", 2, ["{ckpt_trunc}", "readable"]),
    ("predict-nan-weights", "predict {ckpt_nan} {image}", 2, ["{ckpt_nan}", "non-finite"]),
    (
        "predict-nan-state",
        "predict {ckpt} {image} --state " + ",".join(["nan"] * 22),
        2,
        ["--state", "NaN"],
    ),
    (
        "train-nan-shard",
        "train --out {out}/t1 --method bc-ndp --finetune {ds_nan} --smoke --device cpu",
        2,
        ["{ds_nan}/shards/000000/wrist.npy", "non-finite"],
    ),
    (
        "train-trunc-shard",
        "train --out {out}/t2 --method bc-ndp --finetune {ds_trunc} --smoke --device cpu",
        2,
        ["{ds_trunc}/shards/000000/wrist.npy", "unreadable"],
    ),
    (
        "export-damaged",
        "data export-lerobot {ds_trunc} {out}/lr",
        2,
        ["{ds_trunc}/shards/000000/wrist.npy", "unreadable"],
    ),
    ("clips-trunc-csv", "clips --annotations {csv_trunc}", 2, ["{csv_trunc}:3", "truncated"]),
    ("clips-neg-start", "clips --annotations {csv_neg}", 2, ["{csv_neg}:2", "negative"]),
    ("clips-dup-ids", "clips --annotations {csv_dup}", 2, ["{csv_dup}:3", "P01_01_0", "repeats"]),
    (
        "retarget-dup-ids",
        "retarget --videos {empty} --annotations {csv_dup} --task pick --out {out}/rt2",
        2,
        ["{csv_dup}:3", "repeats"],
    ),
    # a checkpoint of the other embodiment / task
    (
        "sim-eval-other-emb",
        "sim eval {ckpt_gripper} --task pick --embodiment leap",
        2,
        ["{ckpt_gripper}", "a gripper policy for pick", "asked for embodiment leap"],
    ),
    (
        "sim-eval-other-task",
        "sim eval {ckpt} --task push",
        2,
        ["{ckpt}", "a leap policy for pick", "asked for task push"],
    ),
    (
        "deploy-other-emb",
        "deploy {ckpt_gripper} --backend xarm+leap --camera {image}",
        2,
        ["{ckpt_gripper}", "gripper policy", "asked for embodiment leap"],
    ),
    ("deploy-other-task", "deploy {ckpt} --task push", 2, ["{ckpt}", "asked for task push"]),
    # unknown enum values: refused with the choices
    ("toy-source", "data toy {out}/t --source alien", 2, ["--source 'alien'", "'human'"]),
    (
        "import-emb",
        "data import-lerobot {empty} {out}/i --embodiment alien",
        2,
        ["--embodiment 'alien'", "'leap', 'gripper'"],
    ),
    ("experiment-task", "experiment table1 --task foo", 2, ["--task 'foo'", "'pick'"]),
    ("experiment-name", "experiment table9", 2, ["'table9'", "'table1'"]),
    (
        "experiment-precision",
        "experiment table1 --precision fp16",
        2,
        ["--precision 'fp16'", "'fp32'"],
    ),
    ("experiment-device-name", "experiment table1 --device gpu", 2, ["--device", "not a device"]),
    ("deploy-task", "deploy {ckpt} --task juggle", 2, ["--task 'juggle'", "'pick'"]),
    ("deploy-backend", "deploy {ckpt} --backend ur5", 2, ["--backend 'ur5'", "'xarm+leap'"]),
    (
        "retarget-gravity",
        "retarget --videos {empty} --annotations {csv_verb} --task pick --out {out}/r --gravity up",
        2,
        ["--gravity 'up'", "'vanishing'"],
    ),
    (
        "train-method",
        "train --out {out}/t --method magic --finetune {ds}",
        2,
        ["--method 'magic'", "'bc-ndp'"],
    ),
    (
        "train-encoder",
        "train --out {out}/t --finetune {ds} --encoder r2d2",
        2,
        ["--encoder 'r2d2'", "'resnet18'"],
    ),
    (
        "collect-split",
        "sim collect --task pick --out {out}/c --split exam",
        2,
        ["--split 'exam'", "'train', 'test'"],
    ),
    ("show-emb", "sim show --task pick --embodiment tentacle", 2, ["--embodiment 'tentacle'"]),
    ("synth-task", "synth --task juggle --out {out}/s", 2, ["--task 'juggle'", "'all'"]),
    ("hand-method", "retarget-hand {file} --method guess", 2, ["--method 'guess'", "'network'"]),
    ("teleop-backend", "teleop --source {file} --backend ur5", 2, ["--backend 'ur5'"]),
    ("visual-encoder", "pretrain-visual --synthetic 2 --encoder r2d2", 2, ["--encoder 'r2d2'"]),
    ("repair-source", "data repair {empty} --source alien", 2, ["--source 'alien'"]),
    ("localise-readout", "localise-visual {file} --readout where", 2, ["--readout 'where'"]),
    # negative counts
    ("toy-n", "data toy {out}/t --n -5", 2, ["--n", "greater than or equal to 1"]),
    ("collect-n", "sim collect --task pick --out {out}/c --n -1", 2, ["--n", "greater"]),
    ("eval-episodes", "sim eval {ckpt} --task pick --episodes -3", 2, ["--episodes", "greater"]),
    ("synth-clips", "synth --task pick --out {out}/s --clips -2", 2, ["--clips", "greater"]),
    ("experiment-episodes", "experiment table1 --episodes 0", 2, ["--episodes", "greater"]),
    (
        "train-steps",
        "train --out {out}/t --finetune {ds} --finetune-steps -1",
        2,
        ["--finetune-steps", "greater"],
    ),
    (
        "retarget-workers",
        "retarget --videos {empty} --annotations {csv_verb} --task pick --out {out}/r --workers 0",
        2,
        ["--workers", "greater"],
    ),
    # an empty folder where data is expected
    ("info-empty", "data info {empty}", 2, ["{empty}", "not a videodex dataset"]),
    ("repair-empty", "data repair {empty}", 2, ["{empty}", "nothing to repair"]),
    ("export-empty", "data export-lerobot {empty} {out}/lr", 2, ["{empty}", "not a videodex"]),
    ("import-empty", "data import-lerobot {empty} {out}/imp", 2, ["{empty}", "LeRobotDataset"]),
    ("train-empty", "train --out {out}/t --finetune {empty}", 2, ["{empty}", "not a videodex"]),
    ("eval-empty", "sim eval {empty} --task pick", 2, ["{empty}", "no such checkpoint"]),
    (
        "list-cache-empty",
        "experiment --list-cache --cache {out}/none",
        2,
        ["{out}/none", "no stage cache"],
    ),
    # an existing file where an output folder (or file) goes; an output under a file (OSError)
    (
        "retarget-out-file",
        "retarget --videos {empty} --annotations {csv_verb} --task pick --out {file}",
        2,
        ["--out {file}", "is a file"],
    ),
    ("collect-out-file", "sim collect --task pick --out {file}", 2, ["--out {file}", "a file"]),
    ("train-out-file", "train --out {file} --finetune {ds}", 2, ["--out {file}", "is a file"]),
    ("deploy-out-file", "deploy {ckpt} --out {file}", 2, ["--out {file}", "is a file"]),
    ("detect-out-folder", "detect {file} --out {empty}", 2, ["--out {empty}", "is a folder"]),
    ("toy-out-file", "data toy {file}", 2, ["{file}", "is a file"]),
    ("toy-under-file", "data toy {file}/ds", 2, ["{file}/ds", "Not a directory"]),  # OSError
    ("hand-under-file", "retarget-hand {file} --out {file}/q.npy", 2, ["{file}", "not a folder"]),
    ("demo-out-file", "demo --out {file}", 2, ["--out {file}", "is a file"]),
    ("synth-out-file", "synth --task pick --out {file}", 2, ["--out {file}", "is a file"]),
    # sources mixed without saying so
    (
        "train-human-finetune",
        "train --out {out}/t --method bc-ndp --finetune {ds_human}",
        2,
        ["{ds_human}", "human", "--allow-mixed-sources"],
    ),
    (
        "collect-into-human",
        "sim collect --task pick --out {ds_human} --smoke",
        2,
        ["{ds_human}", "--allow-mixed-sources"],
    ),
    (
        "retarget-into-robot",
        "retarget --videos {empty} --annotations {csv_verb} --task pick --out {ds}",
        2,
        ["{ds}", "robot", "--allow-mixed-sources"],
    ),
    # a command that ran but produced nothing: exit 1, the reason in words
    (
        "retarget-unknown-verb",
        "retarget --videos {empty} --annotations {csv_verb} --task pick --out {out}/rv",
        1,
        ["{csv_verb}", "grab", "match no task"],
    ),
    # hardware that is not there: a GPU (none here, or fewer than 100), refused before any work;
    # an xArm address that refuses the connection
    ("experiment-device", "experiment table1 --device cuda:99", 2, ["--device cuda:99", "GPU"]),
    (
        "train-device",
        "train --out {out}/t --finetune {ds} --device cuda:99",
        2,
        ["--device cuda:99", "GPU"],
    ),
    (
        "deploy-xarm-refused",
        "deploy {ckpt_gripper} --backend xarm+gripper --xarm-ip 127.0.0.1 "
        "--camera {image} --yes --no-video --no-plots --out {out}/dep",
        2,
        ["xArm 127.0.0.1", "cannot connect"],
    ),
]


@pytest.mark.parametrize(("argv", "code", "names"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_input_gives_one_line_and_exit_2(w, argv, code, names):
    res = runner.invoke(app, argv.format(**w).split())
    out = res.output
    assert isinstance(res.exception, SystemExit), f"{res.exception!r}\n{out}"
    assert res.exit_code == code, out
    assert "Traceback" not in out and "╭" not in out, out  # no traceback, no rich panel
    errors = [line for line in out.splitlines() if "error: " in line]
    assert len(errors) == 1, out
    line = errors[0]
    for name in names:
        assert name.format(**w) in line, line
    prefix = line.split("error: ", 1)[1].split(": ")[0]
    assert line.count(prefix) == 1 or len(prefix) < 8, f"path printed twice: {line}"


def test_the_table_covers_every_command():
    import typer

    def walk(group, path=()):
        for name, cmd in group.commands.items():
            yield from walk(cmd, (*path, name)) if hasattr(cmd, "commands") else [(*path, name)]

    missing = [
        " ".join(p)
        for p in walk(typer.main.get_command(app))
        if p != ("sim", "list") and not any(b[1].startswith(" ".join(p) + " ") for b in BAD)
    ]
    assert not missing, f"commands without a bad-input row: {missing}"


def test_debug_shows_the_traceback(w):
    res = runner.invoke(app, ["--debug", "data", "info", w["missing"]])
    assert res.exit_code == 1 and type(res.exception).__name__ == "DatasetError"
    res = runner.invoke(app, ["data", "info", w["missing"]])
    assert res.exit_code == 2 and isinstance(res.exception, SystemExit)


def test_unknown_verb_is_warned_not_silent(w):
    res = runner.invoke(app, ["clips", "--annotations", w["csv_verb"], "--task", "pick"])
    assert res.exit_code == 0, res.output
    assert "warning:" in res.output and "grab x1" in res.output and "--mapping" in res.output
    assert "0 segments for task pick" in res.stdout


def test_retarget_exits_1_when_every_clip_failed(w, monkeypatch):
    from videodex.retarget import pipeline

    def all_failed(*args, **kwargs):
        out = Path(args[4])
        return pipeline.JobSummary(out, selected=3, ok=0, failed=3, skipped=0, processed=3,
                                   reasons={"no_hand": 2, "tracking_lost": 1}, frames=90,
                                   elapsed_s=1.0, report_md=out / "report.md")  # fmt: skip

    monkeypatch.setattr(pipeline, "retarget", all_failed)
    res = runner.invoke(app, ["retarget", "--videos", w["empty"], "--annotations", w["csv_verb"],
                              "--task", "pick", "--out", f"{w['empty']}/rf"])  # fmt: skip
    assert res.exit_code == 1, res.output
    assert '"ok": 0' in res.stdout  # the figures still come out
    err = [line for line in res.output.splitlines() if "error:" in line]
    assert len(err) == 1 and "none of 3 clips succeeded (no_hand 2, tracking_lost 1)" in err[0]


def test_a_checkpoint_records_its_embodiment_task_and_encoder(w):
    from videodex.policy.predictor import PolicyPredictor

    info = PolicyPredictor.load(w["ckpt_gripper"], "cpu").info
    assert (info.embodiment, info.tasks, info.encoder) == ("gripper", ("pick",), "tiny")
    assert str(info) == "a gripper policy for pick (encoder tiny, camera head)"
