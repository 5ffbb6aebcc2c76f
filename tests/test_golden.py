"""Numerics that must not drift: the DMP integrator and the toy data generator, against golden
files written by tests/golden/regenerate.py."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).resolve().parent / "golden"


def _regenerate_module():
    spec = importlib.util.spec_from_file_location("regenerate", GOLDEN / "regenerate.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_numerics_match_golden_files():
    want = np.load(GOLDEN / "golden.npz")
    got = _regenerate_module().compute()
    assert set(want.files) == set(got)
    np.testing.assert_allclose(got["dmp_rollout"], want["dmp_rollout"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got["toy_actions"], want["toy_actions"], rtol=1e-6, atol=1e-7)
    assert int(got["toy_image_sum"]) == int(want["toy_image_sum"])


def test_closed_form_rollout_matches_golden():
    mod = _regenerate_module()
    from videodex.policy import dmp

    y0, goal, w, dy0 = mod.golden_inputs()
    want = np.load(GOLDEN / "golden.npz")["dmp_rollout"]
    np.testing.assert_allclose(dmp.rollout(y0, goal, w, dy0).numpy(), want, rtol=1e-9, atol=1e-9)
