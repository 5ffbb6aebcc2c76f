"""Test-wide set-up: offscreen MuJoCo rendering (EGL where no display and no MUJOCO_GL) before
any test imports mujoco, so test order does not decide the GL backend (make test exports
MUJOCO_GL=egl)."""

from videodex.gl import default_offscreen

default_offscreen()
