"""Test-wide set-up: offscreen MuJoCo rendering (EGL) before any test imports mujoco, so test
order does not decide the GL backend (make test exports the same)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
