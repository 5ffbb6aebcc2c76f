"""`videodex retarget` (the library job) on synthetic clips recovers their ground truth."""

import numpy as np
import pytest

from videodex.data.store import TrajectoryStore
from videodex.experiments.synth_scoring import episode_errors, stage_errors
from videodex.retarget.pipeline import retarget, select_clips
from videodex.retarget.pipeline_clip import ClipPipelineConfig
from videodex.retarget.wrist import WristConfig
from videodex.synth import SynthConfig, render_corpus


@pytest.mark.slow
def test_retarget_recovers_the_true_wrist(tmp_path):
    corpus = render_corpus("pick", 2, 0, tmp_path / "c", SynthConfig(), progress=False)
    errs = {}
    for gravity in ("surface", "imu"):
        cfg = ClipPipelineConfig(
            detector="synthetic", gravity=gravity, wrist=WristConfig(scale_method="imu")
        )
        out = tmp_path / f"ds_{gravity}"
        s = retarget(corpus.videos, corpus.annotations, "pick", out_dataset=out, workers=1,
                     config=cfg, progress=False, report=False)  # fmt: skip
        assert s.ok == 2, s.reasons
        store = TrajectoryStore(out)
        clips = {c.clip_id: c for c in select_clips(corpus.videos, corpus.annotations, "pick")}
        e = [episode_errors(clips[eid].video, store.read(i, with_image=False), cfg)
             for i, eid in enumerate(store.episode_ids)]  # fmt: skip
        errs[gravity] = {k: float(np.mean([x[k] for x in e])) for k in e[0]}
        st = stage_errors(clips["P80_0000_0"].video, clips["P80_0000_0"], cfg)
        # measured (benchmarks/synth_pipeline.py): gravity surface ~0.05 deg, imu ~0.5 deg
        assert st["gravity_deg"] < (1.0 if gravity == "surface" else 3.0), st
        assert st["camera_tracked"] == 1.0 and st["camera_rot_deg"] < 2.0, st
        assert 0.8 < st["detected"] <= 1.0 and st["kp2d_px"] < 10, st
    for gravity, e in errs.items():
        # measured: ~95 mm / ~8 deg (detector noise through PnP depth dominates), hand ~17 deg
        assert e["wrist_pos_mm"] < 200 and e["wrist_rot_deg"] < 25, (gravity, e)
        assert e["hand_joint_deg"] < 30, (gravity, e)
