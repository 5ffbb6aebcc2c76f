"""A textured synthetic room rendered by ray casting: images and depth with known camera poses.

Test and benchmark input for the odometry (M_C1^Ct) and for surface gravity: every pixel's ray
is intersected with a few textured rectangles (floor, walls, a table), nearest hit wins.
Frames: world z up; camera OpenCV; T_world_cam poses (camera in world).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from videodex.geometry.intrinsics import Intrinsics


@dataclasses.dataclass(frozen=True)
class TexturedPlane:
    """A rectangle origin + a * u_axis + b * v_axis, a in [0, size[0]], b in [0, size[1]] (m),
    with a grey texture (H, W) uint8 stretched over it."""

    origin: np.ndarray
    u_axis: np.ndarray
    v_axis: np.ndarray
    size: tuple[float, float]
    texture: np.ndarray

    @property
    def normal(self) -> np.ndarray:
        n = np.cross(self.u_axis, self.v_axis)
        return n / np.linalg.norm(n)


def random_texture(rng: np.random.Generator, size: int = 512, cells: int = 48) -> np.ndarray:
    """Random blocks plus fine noise: many distinct corners for ORB, no repetition."""
    blocks = rng.integers(0, 256, size=(cells, cells), dtype=np.uint8)
    img = cv2.resize(blocks, (size, size), interpolation=cv2.INTER_NEAREST).astype(np.float32)
    fine = cv2.resize(rng.uniform(-40, 40, size=(size // 4, size // 4)).astype(np.float32),
                      (size, size), interpolation=cv2.INTER_LINEAR)  # fmt: skip
    for _ in range(60):
        c = tuple(int(x) for x in rng.integers(0, size, 2))
        cv2.circle(img, c, int(rng.integers(4, 20)), float(rng.integers(0, 256)), -1)
    return np.clip(cv2.GaussianBlur(img + fine, (3, 3), 0), 0, 255).astype(np.uint8)


def textured_room(rng: np.random.Generator, with_table: bool = True) -> list[TexturedPlane]:
    """Floor (z = 0), four walls 3 m high around x in [-2, 4], y in [-3, 3], and a table top
    (z = 0.75) in front of the origin."""

    def plane(o, u, v, size):
        return TexturedPlane(np.array(o, float), np.array(u, float), np.array(v, float), size,
                             random_texture(rng))  # fmt: skip

    planes = [
        plane([-2, -3, 0], [1, 0, 0], [0, 1, 0], (6.0, 6.0)),  # floor
        plane([4, -3, 0], [0, 1, 0], [0, 0, 1], (6.0, 3.0)),  # front wall
        plane([-2, 3, 0], [1, 0, 0], [0, 0, 1], (6.0, 3.0)),  # left wall
        plane([-2, -3, 0], [1, 0, 0], [0, 0, 1], (6.0, 3.0)),  # right wall
        plane([-2, -3, 0], [0, 1, 0], [0, 0, 1], (6.0, 3.0)),  # back wall
    ]
    if with_table:
        planes.append(plane([0.6, -0.8, 0.75], [1, 0, 0], [0, 1, 0], (1.0, 1.6)))
    return planes


def render(
    planes: list[TexturedPlane], T_world_cam: np.ndarray, intrinsics: Intrinsics
) -> tuple[np.ndarray, np.ndarray]:
    """Grey image (H, W) uint8 and depth (H, W) m (0 where nothing is hit) of one camera."""
    h, w = intrinsics.height, intrinsics.width
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    R = T_world_cam[:3, :3].astype(np.float32)
    c = T_world_cam[:3, 3].astype(np.float32)
    xn = (u - np.float32(intrinsics.cx)) / np.float32(intrinsics.fx)
    yn = (v - np.float32(intrinsics.cy)) / np.float32(intrinsics.fy)
    rays = [R[k, 0] * xn + R[k, 1] * yn + R[k, 2] for k in range(3)]  # world ray, camera z = 1
    best_t = np.full((h, w), np.inf, np.float32)
    image = np.zeros((h, w), np.float32)
    for pl in planes:
        n = pl.normal.astype(np.float32)
        denom = rays[0] * n[0] + rays[1] * n[1] + rays[2] * n[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.float32((pl.origin - c) @ n) / denom
            rel = [c[k] - np.float32(pl.origin[k]) for k in range(3)]
            hit = [rel[k] + t * rays[k] for k in range(3)]
            ua, va = pl.u_axis.astype(np.float32), pl.v_axis.astype(np.float32)
            a = hit[0] * ua[0] + hit[1] * ua[1] + hit[2] * ua[2]
            b = hit[0] * va[0] + hit[1] * va[1] + hit[2] * va[2]
            ok = (
                (t > 1e-3)
                & (a >= 0)
                & (a <= pl.size[0])
                & (b >= 0)
                & (b <= pl.size[1])
                & (t < best_t)
            )
        if not ok.any():
            continue
        th, tw = pl.texture.shape
        mx = np.where(ok, a * np.float32((tw - 1) / pl.size[0]), -1).astype(np.float32)
        my = np.where(ok, b * np.float32((th - 1) / pl.size[1]), -1).astype(np.float32)
        tex = cv2.remap(pl.texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        image[ok] = tex[ok]
        best_t[ok] = t[ok]
    depth = np.where(np.isfinite(best_t), best_t, 0.0).astype(np.float64)  # z = 1: t is depth
    return image.astype(np.uint8), depth


def draw_hand(image: np.ndarray, keypoints_2d: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Paint a textured blob over the convex hull of the hand keypoints (N, 2) px: a moving,
    feature-rich distractor the odometry must mask out. Returns a new image."""
    out = image.copy()
    hull = cv2.convexHull(np.round(keypoints_2d).astype(np.int32))
    mask = np.zeros(image.shape[:2], np.uint8)
    cv2.fillConvexPoly(mask, hull, 255)
    tex = rng.integers(60, 255, size=image.shape[:2], dtype=np.uint8)
    tex = cv2.GaussianBlur(tex, (5, 5), 0)
    out[mask > 0] = tex[mask > 0]
    return out


def render_clip(
    planes: list[TexturedPlane],
    T_world_cam: np.ndarray,
    intrinsics: Intrinsics,
    keypoints_2d: np.ndarray | None,
    rng: np.random.Generator,
) -> tuple[list[np.ndarray], np.ndarray]:
    """Grey frames (T of (H, W) uint8) of a camera path (T, 4, 4), with the hand painted over
    its keypoints (T, 21, 2) px when given, and the first frame's depth (H, W) m."""
    frames, depth0 = [], None
    for i, T in enumerate(T_world_cam):
        img, depth = render(planes, T, intrinsics)
        if depth0 is None:
            depth0 = depth
        if keypoints_2d is not None:
            img = draw_hand(img, keypoints_2d[i], rng)
        frames.append(img)
    return frames, depth0
