"""Human and robot wrist rotations share one nominal frame: a synthetic person's top grasp,
retargeted by the real pipeline, has the rotation of the LEAP expert's top grasp (and a 90 deg
offset in the convention would fail the same check). `test_wrist_anchor` checks the same at the
level of the frames, including a 90 deg turn about the palm normal."""

import json

import numpy as np
import pytest

from videodex.data.store import TrajectoryStore
from videodex.geometry import so3
from videodex.retarget.pipeline import retarget
from videodex.retarget.pipeline_clip import ClipPipelineConfig
from videodex.retarget.wrist import WristConfig, wrist_frame
from videodex.sim.env import SimEnv
from videodex.sim.tasks import expert_rng, make_episodes
from videodex.synth import SynthConfig, render_corpus
from videodex.synth.corpus import gt_path

TOP_DEG = 30.0  # a human grasp is "top" when its palm normal is this close to straight down
MATCH_DEG = 40.0  # the human top grasp tilts its fingers down 0-25 deg and yaws freely-ish


def _grasp_rotation(wrist: np.ndarray) -> np.ndarray:
    """(3, 3) wrist rotation (relative to the nominal) at the lowest point of a (T, 6) path."""
    return so3.exp_so3(wrist[int(np.argmin(wrist[:, 2])), 3:])


def _expert_grasp_rotations(n: int = 6) -> list[np.ndarray]:
    out = []
    for ep in make_episodes("pick", "train", "leap", n, 0):
        env = SimEnv(ep.task, ep.variant, ep.embodiment)
        try:
            start = env.reset(ep)
            plan = env.impl.expert(ep, env.variant, start, expert_rng(ep))
        finally:
            env.close()
        out.append(_grasp_rotation(plan.wrist))
    return out


@pytest.mark.slow
def test_a_human_top_grasp_has_the_experts_rotation(tmp_path):
    cfg = SynthConfig(size=(192, 108), action_s=2.0, segmentation=False)
    corpus = render_corpus("pick", 12, 3, tmp_path / "c", cfg, progress=False)
    pipe = ClipPipelineConfig(detector="synthetic", gravity="imu",
                              wrist=WristConfig(scale_method="imu"))  # fmt: skip
    retarget(corpus.videos, corpus.annotations, "pick", out_dataset=tmp_path / "ds", workers=1,
             config=pipe, progress=False, report=False)  # fmt: skip
    store = TrajectoryStore(tmp_path / "ds")
    videos = {v.stem: v for v in corpus.videos.rglob("*.MP4")}
    experts = _expert_grasp_rotations()
    top = 0
    for i, eid in enumerate(store.episode_ids):
        gt = np.load(gt_path(videos[eid.rsplit("_", 1)[0]]))
        meta = json.loads(str(gt["meta"]))
        k = int(np.argmin(np.abs(gt["times"] - meta["phases"]["grasp"])))
        palm = wrist_frame(gt["keypoints_world"][k].astype(float))[:3, 2]
        if np.degrees(np.arccos(np.clip(-palm[2], -1, 1))) > TOP_DEG:
            continue  # a side grasp: the expert has none to compare with
        top += 1
        R_h = _grasp_rotation(store.read(i, with_image=False).wrist.astype(float))
        # the closest expert top grasp (the experts' yaw follows the object's)
        angle = min(np.degrees(so3.angle_between(R_h, R_e)) for R_e in experts)
        assert angle < MATCH_DEG, (eid, angle)
        # the same clip with the human rotations taken relative to a nominal turned 90 deg
        # about the fingers or the palm's width (the bug this test guards against) is far from
        # every expert (a turn about the palm normal is a yaw, which the objects' yaw blurs)
        for turn in (so3.rot_x(np.pi / 2), so3.rot_y(np.pi / 2)):
            off = turn @ R_h
            assert min(np.degrees(so3.angle_between(off, R_e)) for R_e in experts) > MATCH_DEG
    assert top >= 2, f"only {top} top grasps among {len(store)} clips"
