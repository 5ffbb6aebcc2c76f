"""Offscreen rendering (MuJoCo's renderer). On a headless machine MUJOCO_GL=egl must be set
before mujoco is imported: the entry points do it (`videodex.gl.default_offscreen`).

`Cameras` keeps one `mujoco.Renderer` per image size for a model, so rendering the policy's first
image and recording video frames do not re-create GL contexts. Images are (H, W, 3) uint8 RGB.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from videodex.gl import OffscreenGLError
from videodex.sim.scene import IMAGE_SIZE, POLICY_CAMERA


class Cameras:
    """Renderers of one model, keyed by (height, width). Call `close()` (or use `with`)."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}

    def render(
        self,
        data: mujoco.MjData,
        camera: str = POLICY_CAMERA,
        height: int = IMAGE_SIZE,
        width: int | None = None,
    ) -> np.ndarray:
        """(height, width, 3) uint8 RGB image of `data` seen from the named camera."""
        width = height if width is None else width
        key = (int(height), int(width))
        r = self._renderers.get(key)
        if r is None:
            try:
                r = mujoco.Renderer(self.model, *key)
            except Exception as e:  # no GL platform loaded / no device
                raise OffscreenGLError.explain(e) from e
            self._renderers[key] = r
        r.update_scene(data, camera)
        return r.render().copy()

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self) -> Cameras:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_strip(path: str | Path, images: list[np.ndarray]) -> Path:
    """Save images of equal height side by side as one PNG."""
    from videodex.video.images import write_image

    h = min(i.shape[0] for i in images)
    strip = np.concatenate([i[:h] for i in images], axis=1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_image(path, strip)
    return path
