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
