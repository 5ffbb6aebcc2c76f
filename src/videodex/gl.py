"""MuJoCo's offscreen OpenGL backend: the one rule, applied where a process starts.

MuJoCo reads MUJOCO_GL once, when `mujoco` is first imported (its `__init__` imports
`mujoco.rendering.classic.gl_context`, which picks EGL, OSMesa or GLFW from the variable at that
moment), not when a `mujoco.Renderer` or GL context is created. Setting the variable after
`import mujoco` does not change the backend of that process (checked with mujoco 4.0.1 on a
machine without a display: set before the import, a Renderer renders with EGL; set after it,
the Renderer fails with "an OpenGL platform library has not been loaded"). It still reaches
child processes started later, which import mujoco afresh.

So `default_offscreen()` is called where a process starts, before anything imports mujoco:
the command line (`videodex.cli`), tests/conftest.py, the benchmarks, and the synth corpus
before it spawns its render workers (fresh processes that import mujoco themselves). No stage
package sets it when imported. A library user on a machine without a display sets MUJOCO_GL=egl
(or calls `default_offscreen()`) before importing mujoco; if they did not, the renderers
(`sim.render`, `synth.offscreen`, the hand-retargeting preview) raise `OffscreenGLError`, which
says so, instead of MuJoCo's bare "an OpenGL platform library has not been loaded".
"""

from __future__ import annotations

import os

from videodex.errors import VideodexError


class OffscreenGLError(VideodexError, RuntimeError):
    """MuJoCo could not open an offscreen OpenGL context."""

    @classmethod
    def explain(cls, error: Exception) -> OffscreenGLError:
        """The error to raise when making a MuJoCo renderer / GL context failed with `error`."""
        value = os.environ.get("MUJOCO_GL")
        return cls(
            f"MuJoCo could not render offscreen ({error}); MUJOCO_GL is {value!r}. On a machine "
            "without a display set MUJOCO_GL=egl (or osmesa) before mujoco is imported, or call "
            "videodex.gl.default_offscreen() first (`videodex ...` commands do this)"
        )


def default_offscreen() -> str | None:
    """Use EGL when MUJOCO_GL is unset and there is no X display (DISPLAY unset or empty).

    A value the user set (egl, osmesa, glfw, ...) is kept, and with a display MuJoCo's own default
    (GLFW) is left alone. Returns MUJOCO_GL as it now is (None: unset). Takes effect only if
    mujoco is not imported yet in this process (module docstring).
    """
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"
    return os.environ.get("MUJOCO_GL")
