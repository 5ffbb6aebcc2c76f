"""A lean offscreen MuJoCo renderer: RGB, per-geom segmentation and metric depth.

One OpenGL context per process is kept and reused for every model (creating a context costs
~0.3 s with software EGL; a model's `MjrContext` ~0.08 s), so a corpus of hundreds of small
scenes does not pay for a context per clip. Shadows and reflections are off. On a headless
machine MUJOCO_GL=egl must be set before mujoco is imported (`videodex.gl.default_offscreen`,
which importing `videodex.synth` runs).
"""

from __future__ import annotations

import mujoco
import numpy as np

from videodex.gl import OffscreenGLError

_GL: dict[str, object] = {}


def _context(width: int, height: int):
    from mujoco import gl_context

    ctx = _GL.get("ctx")
    if ctx is None or _GL["size"][0] < width or _GL["size"][1] < height:  # type: ignore[index]
        if ctx is not None:
            ctx.free()  # type: ignore[attr-defined]
        ctx = gl_context.GLContext(max(width, 640), max(height, 480))
        _GL.update(ctx=ctx, size=(max(width, 640), max(height, 480)))
    ctx.make_current()  # type: ignore[attr-defined]
    return ctx


class Offscreen:
    """Render one model from its camera `camera` at (height, width). Use as a context manager
    or call `close()`."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int, camera: str) -> None:
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self.model, self.h, self.w = model, height, width
        try:
            _context(width, height)
            self.con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50)
        except Exception as e:  # no GL platform loaded / no device
            raise OffscreenGLError.explain(e) from e
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.con)
        self.scene = mujoco.MjvScene(model, maxgeom=2000)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self.opt = mujoco.MjvOption()
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.cam.fixedcamid = model.camera(camera).id
        self.pert = mujoco.MjvPerturb()
        self.rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), np.uint8)
        self._depth = np.empty((height, width), np.float32)

    def _update(self, data: mujoco.MjData) -> None:
        mujoco.mjv_updateScene(self.model, data, self.opt, self.pert, self.cam,
                               mujoco.mjtCatBit.mjCAT_ALL, self.scene)  # fmt: skip

    def rgb(self, data: mujoco.MjData) -> np.ndarray:
        """(H, W, 3) uint8 RGB."""
        self._update(data)
        mujoco.mjr_render(self.rect, self.scene, self.con)
        mujoco.mjr_readPixels(self._rgb, None, self.rect, self.con)
        return np.flipud(self._rgb).copy()

    def rgb_and_depth(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """(H, W, 3) uint8 RGB and (H, W) float32 depth along the optical axis (m)."""
        self._update(data)
        mujoco.mjr_render(self.rect, self.scene, self.con)
        mujoco.mjr_readPixels(self._rgb, self._depth, self.rect, self.con)
        extent = self.model.stat.extent
        near, far = self.model.vis.map.znear * extent, self.model.vis.map.zfar * extent
        d = near / (1 - self._depth * (1 - near / far))
        return np.flipud(self._rgb).copy(), np.flipud(d).astype(np.float32)

    def geom_ids(self, data: mujoco.MjData) -> np.ndarray:
        """(H, W) int32 geom id per pixel, -1 where no geom is seen."""
        self._update(data)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 1
        self.scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1
        try:
            mujoco.mjr_render(self.rect, self.scene, self.con)
            mujoco.mjr_readPixels(self._rgb, None, self.rect, self.con)
        finally:
            self.scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 0
            self.scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 0
        img = np.flipud(self._rgb).astype(np.int32)
        seg = img[..., 0] + (img[..., 1] << 8) + (img[..., 2] << 16)  # segid + 1, 0 = none
        lut = np.full(self.scene.ngeom + 1, -1, np.int32)
        for i in range(self.scene.ngeom):
            g = self.scene.geoms[i]
            if g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lut[g.segid + 1] = g.objid
        return lut[np.clip(seg, 0, self.scene.ngeom)]

    def close(self) -> None:
        if self.con is not None:
            self.con.free()
            self.con = None

    def __enter__(self) -> Offscreen:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
