"""The localising prior's frames: the object's pixel in human frames (from a clip's annotation)
and in robot-camera frames of the workspace lands on the object."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from videodex.experiments import visual_data as vd
from videodex.sim.env import SimEnv
from videodex.sim.scene import IMAGE_SIZE
from videodex.sim.tasks import make_episodes
from videodex.synth import SynthConfig
from videodex.synth.corpus import render_corpus
from videodex.synth.scene import Label
from videodex.video.testvideo import write_coded_video

SHORT = SynthConfig(action_s=1.0, pre_roll_s=0.5, post_s=0.1, segmentation=True)


def test_a_clip_without_an_object_annotation_is_refused_by_name(tmp_path):
    video = write_coded_video(tmp_path / "P01_0001.MP4", 6)
    with pytest.raises(vd.VisualDataError, match=r"P01_0001\.MP4.*object annotation"):
        vd.object_frames([vd.ClipSpec(video)])


@pytest.mark.slow
def test_human_object_pixels_land_on_the_object(tmp_path):
    corpus = render_corpus("pick", 2, 0, tmp_path / "corpus", SHORT, progress=False)
    specs = vd.find_videos([corpus.videos])
    size = 128
    images, uv = vd.object_frames(specs, per_clip=4, size=size)
    assert len(images) >= 6 and images.shape[1:] == (size, size, 3)
    assert np.abs(uv).max() <= 1
    # each target is on the object in one of the clips' frames (its segmentation, cropped as
    # the images are; the head turns during a clip, so each frame has its own centroid)
    centres = []
    for spec in specs:
        with np.load(spec.video.with_name(spec.video.stem + ".gt.npz")) as gt:
            seg = gt["segmentation"]
        h, w = seg.shape[1:]
        x0 = (w - h) // 2
        for frame in seg[:, :, x0 : x0 + h] == Label.OBJECT:
            ys, xs = np.nonzero(frame)
            if len(xs) > 10:
                centres.append([(xs.mean() + 0.5) / h * 2 - 1, (ys.mean() + 0.5) / h * 2 - 1])
    dist = np.linalg.norm(uv[:, None] - np.array(centres)[None], axis=2).min(1)
    hits = int((dist < 0.15).sum())
    assert hits == len(uv), (dist, len(uv))


def test_workspace_pixels_land_on_the_object():
    """The target of each robot frame is where the object's pixels are (render with the object
    in place and moved away: the difference is the object)."""
    images, uv = vd.workspace_frames(["pick"], "head", per_task=3, seed=101)
    assert images.shape == (3, IMAGE_SIZE, IMAGE_SIZE, 3) and np.abs(uv).max() <= 1
    for k, ep in enumerate(make_episodes("pick", "train", "leap", 3, seed=101)):
        env = SimEnv("pick", ep.variant, "leap")
        try:
            env.reset(ep)
            with_obj = env.first_image(IMAGE_SIZE, "head")
            np.testing.assert_array_equal(with_obj, images[k])
            adr = env.model.jnt_qposadr[env.model.body("object").jntadr[0]]
            env.data.qpos[adr + 2] -= 5.0
            mujoco.mj_forward(env.model, env.data)
            without = env.first_image(IMAGE_SIZE, "head")
        finally:
            env.close()
        diff = np.abs(with_obj.astype(int) - without.astype(int)).sum(-1) > 30
        ys, xs = np.nonzero(diff)
        centre = np.array(
            [(xs.mean() + 0.5) / IMAGE_SIZE * 2 - 1, (ys.mean() + 0.5) / IMAGE_SIZE * 2 - 1]
        )
        assert np.abs(centre - uv[k]).max() < 0.08, (k, centre, uv[k])


@pytest.mark.slow
def test_the_localise_visual_command_smoke(tmp_path):
    import json

    from typer.testing import CliRunner

    from videodex.cli import app
    from videodex.policy.encoders import build_encoder

    corpus = render_corpus("pick", 2, 0, tmp_path / "corpus", SHORT, progress=False)
    out = tmp_path / "lv"
    res = CliRunner().invoke(app, ["localise-visual", str(corpus.videos), "--out", str(out),
                                   "--readout", "point", "--smoke"])  # fmt: skip
    assert res.exit_code == 0, res.output
    text = res.output[res.output.index('{"encoder"') :]  # after the progress bars
    summary = json.loads(text.splitlines()[0])
    assert set(summary["error"]) == {"human", "robot"}
    assert build_encoder("tiny", out / "encoder.pt", weights_format="videodex").out_dim == 2
