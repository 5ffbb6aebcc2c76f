"""The one MUJOCO_GL rule (`videodex.gl.default_offscreen`): EGL only where nothing else is set."""

import pytest

from videodex.gl import default_offscreen


def test_unset_without_a_display_gives_egl(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    assert default_offscreen() == "egl"
    monkeypatch.setenv("DISPLAY", "")  # an empty DISPLAY is no display either
    monkeypatch.delenv("MUJOCO_GL")
    assert default_offscreen() == "egl"


@pytest.mark.parametrize("display", [None, ":0"])
def test_a_users_value_is_kept(monkeypatch: pytest.MonkeyPatch, display: str | None) -> None:
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    if display is None:
        monkeypatch.delenv("DISPLAY", raising=False)
    else:
        monkeypatch.setenv("DISPLAY", display)
    assert default_offscreen() == "osmesa"


def test_a_display_leaves_mujocos_default(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setenv("DISPLAY", ":0")
    assert default_offscreen() is None


@pytest.mark.slow
@pytest.mark.parametrize("renderer", ["sim", "synth"])
def test_rendering_without_a_gl_platform_says_what_to_set(renderer: str, tmp_path) -> None:
    """A library user who imports mujoco without MUJOCO_GL on a machine without a display gets
    one clear error naming MUJOCO_GL, from both renderers, instead of MuJoCo's bare message."""
    import os
    import subprocess
    import sys

    if os.environ.get("DISPLAY"):
        pytest.skip("a display is present: MuJoCo's default backend (GLFW) may render here")
    script = (
        "import sys, mujoco\n"
        "from videodex.gl import OffscreenGLError\n"
        'm = mujoco.MjModel.from_xml_string(\'<mujoco><worldbody><camera name="c"/>'
        '<geom size=".1"/></worldbody></mujoco>\')\n'
        "try:\n"
        "    if sys.argv[1] == 'sim':\n"
        "        from videodex.sim.render import Cameras\n"
        "        Cameras(m).render(mujoco.MjData(m), 'c', 8)\n"
        "    else:\n"
        "        from videodex.synth.offscreen import Offscreen\n"
        "        Offscreen(m, 8, 8, 'c')\n"
        "    print('rendered')\n"
        "except OffscreenGLError as e:\n"
        "    print('clear:', e)\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MUJOCO_GL")}
    proc = subprocess.run([sys.executable, "-c", script, renderer], env=env, capture_output=True,
                          text=True, timeout=120, cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = proc.stdout.strip()
    if out == "rendered":
        pytest.skip("this machine renders without MUJOCO_GL (a virtual display is present)")
    assert out.startswith("clear:") and "MUJOCO_GL=egl" in out, out
