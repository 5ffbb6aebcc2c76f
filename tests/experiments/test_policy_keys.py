"""A policy's key names the encoder weights it was trained from: two visual priors (or two
versions of a user's file) never share a trained policy."""

from __future__ import annotations

from videodex.data.trajectory import Task
from videodex.experiments.cache import StageCache
from videodex.experiments.cells import Context, weights_key
from videodex.experiments.recipe import SCALES


def test_two_visual_priors_and_two_user_files_get_two_keys(tmp_path):
    ctx = Context(StageCache(tmp_path / "cache"), SCALES["quick"], (Task.PICK,))
    a = tmp_path / "cache" / "visual-prior" / "aaaa" / "visual" / "encoder.pt"
    b = tmp_path / "cache" / "visual-prior" / "bbbb" / "visual" / "encoder.pt"
    for p in (a, b):
        p.parent.mkdir(parents=True)
        p.write_bytes(b"weights")
    assert weights_key(ctx, str(a)) != weights_key(ctx, str(b))  # same file name, same bytes
    assert weights_key(ctx, str(a)) == "visual-prior/aaaa/visual/encoder.pt"
    user = tmp_path / "r3m.pt"
    user.write_bytes(b"one")
    first = weights_key(ctx, str(user))
    user.write_bytes(b"two")  # replaced in place: another encoder
    assert weights_key(ctx, str(user)) != first
    assert weights_key(ctx, None) is None


def test_the_action_point_keys_a_policy_only_when_it_is_not_the_wrist():
    import dataclasses

    import pytest

    from videodex.experiments.recipe import ConfigError, Recipe
    from videodex.experiments.stages import learner_key

    scale = SCALES["full"]  # the paper's protocol acts on the wrist
    wrist = learner_key(scale.resolve(Recipe()))
    assert "action_point" not in wrist  # keys of policies trained before the option stay
    assert learner_key(scale.resolve(Recipe(action_point="wrist"))) == wrist
    grasp = learner_key(scale.resolve(Recipe(action_point="grasp")))
    assert grasp == {**wrist, "action_point": "grasp"}
    on_grasp = dataclasses.replace(scale, action_point="grasp")
    assert learner_key(on_grasp.resolve(Recipe())) == grasp  # the scale's default fills in
    assert learner_key(on_grasp.resolve(Recipe(action_point="wrist"))) == wrist
    assert SCALES["demo"].action_point == "grasp"  # chosen on train objects
    with pytest.raises(ConfigError, match="action_point"):
        Recipe(action_point="palm")


def test_the_prior_normaliser_keys_only_videodex_and_only_when_it_is_not_the_robots():
    from videodex.experiments.recipe import Recipe
    from videodex.experiments.stages import learner_key
    from videodex.policy.config import Method

    scale = SCALES["full"]
    base = learner_key(scale.resolve(Recipe()))
    assert "normalizer" not in base
    assert learner_key(scale.resolve(Recipe(normalizer="stage"))) == {**base, "normalizer": "stage"}
    bc = learner_key(scale.resolve(Recipe(method=Method.BC_NDP)))
    assert learner_key(scale.resolve(Recipe(method=Method.BC_NDP, normalizer="stage"))) == bc
    import dataclasses

    import pytest

    from videodex.experiments.recipe import ConfigError

    with pytest.raises(ConfigError, match="normalizer"):
        dataclasses.replace(scale, normalizer="merged")  # not a prior normaliser


def test_the_grasp_transfer_keys_only_videodex_and_only_when_it_is_not_the_wrist(tmp_path):
    """A grasp-transfer policy and its human dataset get their own keys; the wrist (the
    paper's) keeps the keys of before the option, and a robot-only method ignores it."""
    import dataclasses

    import pytest

    from videodex.experiments import stages
    from videodex.experiments.recipe import ConfigError, Recipe
    from videodex.experiments.stages import learner_key
    from videodex.policy.config import Method

    scale = SCALES["full"]
    base = learner_key(scale.resolve(Recipe()))
    assert "transfer" not in base
    assert learner_key(scale.resolve(Recipe(transfer="wrist"))) == base
    assert learner_key(scale.resolve(Recipe(transfer="grasp"))) == {**base, "transfer": "grasp"}
    bc = learner_key(scale.resolve(Recipe(method=Method.BC_NDP)))
    assert learner_key(scale.resolve(Recipe(method=Method.BC_NDP, transfer="grasp"))) == bc
    on_grasp = dataclasses.replace(scale, transfer="grasp")
    assert on_grasp.resolve(Recipe()).transfer == "grasp"
    assert on_grasp.resolve(Recipe(transfer="wrist")).transfer == "wrist"
    with pytest.raises(ConfigError, match="transfer"):
        Recipe(transfer="elbow")
    with pytest.raises(ConfigError, match="transfer"):
        dataclasses.replace(scale, transfer="elbow")
    # the human dataset's key: the same as before for the wrist, its own for the grasp
    keys = []

    class Cache:
        def run(self, name, key, make):
            keys.append((name, key))
            return tmp_path / name

    for transfer in ("wrist", "grasp"):
        stages.human_dataset(Cache(), scale.resolve(Recipe(transfer=transfer)), "pick", scale)
    _, (_, wrist), _, (_, grasp) = keys
    assert "transfer" not in wrist and grasp == {**wrist, "transfer": "grasp"}
