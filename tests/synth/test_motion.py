"""The hand script: CLASSIC reproduces the old corpora bit for bit, VARIED draws human variety
(top and side grasps, approaches from above and behind, rests at two heights) without the hand
passing through the object or the counter.

The golden `golden/classic_script.npz` was written by the script as it was before
`ScriptStyle` existed; regenerate it only for an intended change of CLASSIC (and say so in the
commit): `.venv/bin/python tests/synth/test_motion.py`.
"""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from videodex.data.trajectory import HandSide
from videodex.geometry.intrinsics import gopro_default
from videodex.synth import SynthConfig, fingers
from videodex.synth.clip import _set_free, fovy_deg, object_poses, render_clip, wrap_closure
from videodex.synth.config import SynthConfigError
from videodex.synth.motion import (
    Approach,
    Grasp,
    Grip,
    ScriptStyle,
    Timing,
    hand_low,
    script_task,
    wrist_poses,
)
from videodex.synth.person import Person, sample_person
from videodex.synth.scene import OBJECT_BODY, TaskObjects, build_kitchen

GOLDEN = Path(__file__).resolve().parent / "golden" / "classic_script.npz"
GOLDEN_CASES = [(t, s) for t in ("pick", "place") for s in (0, 1, 2)] + [
    (t, 0) for t in ("rotate", "open", "cover", "uncover", "push")
]


def _inputs(seed: int, task: str) -> tuple[Person, TaskObjects, Timing]:
    """A person, the task's objects and a timing drawn from `seed` (numpy's stable generator;
    independent of `scene` so the golden only pins `motion`). Seed 2 is a left hand."""
    r = np.random.default_rng(1000 + seed)
    side = HandSide.LEFT if seed == 2 else HandSide.RIGHT
    person = Person(hand_length=float(r.uniform(0.18, 0.2)), side=side)
    H = float(r.uniform(0.88, 0.96))
    rad, h = float(r.uniform(0.028, 0.042)), float(r.uniform(0.07, 0.12))
    start = np.array([r.uniform(0.55, 0.68), r.uniform(-0.12, 0.12), H])
    target = None
    if task == "place":
        target = start + np.array([r.uniform(-0.05, 0.08), -r.uniform(0.18, 0.25), 0.012])
    extra = {"travel": 0.12, "handle_offset": 0.035, "push": 0.05}
    if task in ("cover", "uncover", "push", "open"):
        target = start + np.array([0.05, -0.2, 0.0])
    obj = TaskObjects(task, start, (rad, h), target, 0.5 * h, float(r.uniform(-np.pi, np.pi)),
                      extra)  # fmt: skip
    return person, obj, Timing(1.0, 3.0 if seed < 2 else 1.5, 0.2)


def classic_arrays() -> dict[str, np.ndarray]:
    """Keyframes, events and the next rng draw of the CLASSIC script for GOLDEN_CASES."""
    out = {}
    for task, seed in GOLDEN_CASES:
        person, obj, timing = _inputs(seed, task)
        rng = np.random.default_rng(seed)
        s = script_task(rng, task, obj, person, timing, style=ScriptStyle.CLASSIC)
        k = f"{task}_{seed}_"
        out[k + "times"], out[k + "positions"] = s.keys.times, s.keys.positions
        out[k + "rotations"], out[k + "scalars"] = s.keys.rotations, s.keys.scalars
        drop = np.nan if s.drop_to is None else s.drop_to
        # the next draw pins how many draws the script took (the renderer draws on after it)
        out[k + "events"] = np.array([s.t_grasp, s.t_release, drop, s.noise_m, s.noise_seed,
                                      rng.random()])  # fmt: skip
        out[k + "tip_local"] = s.tip_local
    return out


def test_classic_script_matches_the_golden():
    """Equal to the golden to 1e-15 absolute: values that should be 0 come out as +-6e-20 on
    some CPUs (fused multiply-add in numpy's kernels), any change to the script is far larger."""
    with np.load(GOLDEN) as z:
        want = {k: z[k] for k in z.files}
    got = classic_arrays()
    assert sorted(got) == sorted(want)
    for k, v in want.items():
        assert got[k].shape == v.shape and got[k].dtype == v.dtype, k
        np.testing.assert_allclose(got[k], v, rtol=0, atol=1e-15, err_msg=k)


def _varied(seed: int, task: str, side: HandSide):
    person, obj, timing = _inputs(seed % 2, task)  # seeds 0, 1: 3 s actions
    person = Person(hand_length=person.hand_length, side=side)
    s = script_task(np.random.default_rng(seed), task, obj, person, timing, "varied")
    return s, obj, person


@pytest.mark.parametrize("task", ["pick", "place"])
def test_varied_draws_both_grasps_approaches_and_rest_heights(task):
    grasps, approaches, rest_dz = [], [], []
    for seed in range(40):
        side = HandSide.RIGHT if seed % 4 else HandSide.LEFT
        s, obj, person = _varied(seed, task, side)
        assert s.style is ScriptStyle.VARIED and s.grip is Grip.POWER
        grasps.append(s.grasp)
        approaches.append(s.approach)
        rest = s.keys.positions[0]
        rest_dz.append(rest[2] - obj.start[2])
        # the rest is on the acting hand's side, in front of the counter's edge (x < 0.35)
        assert rest[1] * (1 if side is HandSide.RIGHT else -1) < -0.2 and rest[0] < 0.25
        p, R, _ = s.keys.evaluate(np.array([s.t_grasp]))
        if s.grasp is Grasp.TOP:
            palm_normal = R[0, :, 0]
            assert np.degrees(np.arccos(-palm_normal[2])) < 30, palm_normal
            top = obj.start[2] + obj.size[1]
            assert p[0, 2] > top and p[0, 2] - hand_low(R[0], person) > top - 0.002
        else:  # side grasp: the palm faces the object sideways
            assert abs(R[0, 2, 0]) < 0.2
        if s.approach is Approach.ABOVE:
            pre = s.keys.positions[2] - s.keys.positions[3]
            assert 0.08 <= pre[2] <= 0.16
    assert set(grasps) == {Grasp.TOP, Grasp.SIDE}
    assert set(approaches) == {Approach.ABOVE, Approach.SIDE}
    assert 10 <= grasps.count(Grasp.TOP) <= 30  # TOP_GRASP_SHARE = 0.5
    assert min(rest_dz) < 0.07 and max(rest_dz) > 0.2  # low (3-7 cm) and raised (10-25 cm)
    assert np.mean(np.array(rest_dz) > 0.09) == pytest.approx(0.5, abs=0.2)


def test_varied_covers_the_other_tasks_and_classic_stays_the_default_of_script_task():
    for task in ("rotate", "open", "cover", "uncover", "push"):
        kinds = {_varied(seed, task, HandSide.RIGHT)[0].approach for seed in range(12)}
        assert kinds == ({Approach.SIDE} if task == "open" else set(Approach)), task
    person, obj, timing = _inputs(0, "pick")
    a = script_task(np.random.default_rng(5), "pick", obj, person, timing)
    assert a.style is ScriptStyle.CLASSIC and a.grasp is Grasp.SIDE


def test_config_saves_the_script_style_and_old_configs_read_as_classic():
    cfg = SynthConfig()
    assert cfg.script is ScriptStyle.VARIED and cfg.side is HandSide.RIGHT
    d = cfg.to_dict()
    assert d["script"] == "varied"
    assert SynthConfig.from_dict(d) == cfg
    old = {k: v for k, v in d.items() if k != "script"}  # saved before the key existed
    assert SynthConfig.from_dict(old).script is ScriptStyle.CLASSIC
    assert SynthConfig(script="classic").script is ScriptStyle.CLASSIC
    with pytest.raises(SynthConfigError, match="script"):
        SynthConfig(script="robot")


def _distances(kitchen, T_wrist, q, T_obj):
    """(min over the fingers and palm of the signed distance to the object, the same for the
    thumb, min over the whole hand to the counter top) m, posed by FK."""
    m = kitchen.model
    d = mujoco.MjData(m)
    _set_free(m, d, kitchen.hand.wrist_body, T_wrist)
    _set_free(m, d, OBJECT_BODY, T_obj)
    d.qpos[[m.jnt_qposadr[m.joint(j).id] for j in kitchen.hand.joints]] = q
    mujoco.mj_kinematics(m, d)
    hand = [g for g in range(m.ngeom) if m.geom(g).name.startswith("hand_")]
    obj = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body(OBJECT_BODY).id]
    ft = np.zeros(6)

    def dist(a, b):
        return min(mujoco.mj_geomDistance(m, d, i, j, 0.05, ft) for i in a for j in b)

    thumb = [g for g in hand if "thumb" in m.geom(g).name or "thenar" in m.geom(g).name]
    return (dist([g for g in hand if g not in thumb], obj), dist(thumb, obj),
            dist(hand, [m.geom("counter_top").id]))  # fmt: skip


@pytest.mark.parametrize(("seed", "side"), [(1, "right"), (3, "right"), (4, "right"), (5, "left")])
def test_top_grasp_neither_enters_the_object_nor_the_counter(seed, side):
    """The renderer's path (person, kitchen, script, wrap closure) without rendering: fingers and
    palm stay outside the cup during the reach and the grasp (thumb: within 1.5 cm, as the side
    grasp; `clip.wrap_closure` does not stop it), nothing goes below the counter top."""
    rng = np.random.default_rng(seed)
    person = sample_person(rng, HandSide(side))
    kitchen = build_kitchen(rng, "pick", person, fovy_deg(gopro_default(128, 72)))
    script = script_task(rng, "pick", kitchen.objects, person, Timing(), style="varied")
    assert script.grasp is Grasp.TOP
    times = np.arange(0.0, 4.2, 1 / 15)
    T_w, closure = wrist_poses(script, times)
    offsets = fingers.style_offsets(rng)
    closure = np.minimum(closure, wrap_closure(kitchen, script, T_w, closure, offsets))
    assert closure.max() > 0.25  # the fingers close round the cup until they touch it
    q = fingers.finger_angles(script.grip, closure, offsets)
    T_o = object_poses(script, kitchen, T_w, times)
    for i in np.flatnonzero(times <= script.t_grasp + 0.3):
        hand_obj, thumb_obj, counter = _distances(kitchen, T_w[i], q[i], T_o[i])
        assert hand_obj > -0.008 and thumb_obj > -0.015 and counter > 0.0, (times[i], hand_obj,
                                                                            thumb_obj, counter)  # fmt: skip


def test_rendered_varied_top_grasp_lifts_the_cup():
    cfg = SynthConfig(size=(128, 72), pre_roll_s=0.5, action_s=1.5, post_s=0.1,
                      segmentation=False)  # fmt: skip
    clip = render_clip(1, "pick", cfg)  # seed 1 draws a top grasp from above
    k = int(np.argmax(clip.times >= clip.phases["grasp"]))
    palm_normal = clip.T_world_wrist[k, :3, 0]
    assert np.degrees(np.arccos(-palm_normal[2])) < 30
    z = clip.T_world_object[:, 2, 3]
    assert np.all(z[:k] == z[0]) and z[-1] > z[0] + 0.08
    assert clip.T_world_wrist[k, 2, 3] > z[0] + 0.07  # above the cup (7-12 cm tall)
    assert clip.valid[clip.first_action]


if __name__ == "__main__":
    np.savez_compressed(GOLDEN, **classic_arrays())
    print(f"wrote {GOLDEN}")
