"""MuJoCo's offscreen OpenGL backend: the one rule, applied where a process starts.

MuJoCo reads MUJOCO_GL once, when `mujoco` is first imported (its `__init__` imports
`mujoco.rendering.classic.gl_context`, which picks EGL, OSMesa or GLFW from the variable at that
moment), not when a `mujoco.Renderer` or GL context is created. Setting the variable after
`import mujoco` does not change the backend of that process (checked with mujoco 4.0.1 on a
machine without a display: set before the import, a Renderer renders with EGL; set after it,
the Renderer fails with "an OpenGL platform library has not been loaded"). It still reaches
child processes started later, which import mujoco afresh.

So `default_offscreen()` is called before anything imports mujoco: by the command line
(`videodex.cli`), tests/conftest.py, the benchmarks, the two packages a library user renders
through (`videodex.synth`, `videodex.teleop`) when they are imported, and the synth corpus before
it spawns its render workers. The renderers themselves (`sim.render`, `synth.offscreen`) do not
call it: by the time they run, mujoco is imported and the choice is made.
"""

from __future__ import annotations

import os


def default_offscreen() -> str | None:
    """Use EGL when MUJOCO_GL is unset and there is no X display (DISPLAY unset or empty).

    A value the user set (egl, osmesa, glfw, ...) is kept, and with a display MuJoCo's own default
    (GLFW) is left alone. Returns MUJOCO_GL as it now is (None: unset). Takes effect only if
    mujoco is not imported yet in this process (module docstring).
    """
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"
    return os.environ.get("MUJOCO_GL")
