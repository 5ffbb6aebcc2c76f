"""Regenerate the golden files of tests/test_golden.py. Run only when a change of numerics is
intended, and say so in the commit: `.venv/bin/python tests/golden/regenerate.py`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def golden_inputs():
    import torch

    g = torch.Generator().manual_seed(1234)
    y0 = torch.randn(2, 22, generator=g, dtype=torch.float64)
    goal = torch.randn(2, 22, generator=g, dtype=torch.float64)
    w = 50 * torch.randn(2, 22, 300, generator=g, dtype=torch.float64)
    dy0 = torch.randn(2, 22, generator=g, dtype=torch.float64)
    return y0, goal, w, dy0


def compute() -> dict[str, np.ndarray]:
    from videodex.data import toy
    from videodex.data.trajectory import Embodiment, Source
    from videodex.policy import dmp

    y0, goal, w, dy0 = golden_inputs()
    traj, _ = toy.make_episode(42, source=Source.HUMAN, split="train", embodiment=Embodiment.LEAP)
    return {
        "dmp_rollout": dmp.rollout_reference(y0, goal, w, dy0).numpy(),
        "toy_actions": traj.actions,
        "toy_image_sum": np.array(traj.image.astype(np.int64).sum()),
    }


if __name__ == "__main__":
    np.savez_compressed(HERE / "golden.npz", **compute())
    print(f"wrote {HERE / 'golden.npz'}")
