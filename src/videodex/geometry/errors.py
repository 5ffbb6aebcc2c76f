"""Typed exceptions of the geometry package (pure math: bad shapes, degenerate inputs)."""

from __future__ import annotations


class GeometryError(ValueError):
    """Base class: an input that the geometry functions cannot work with."""


class ShapeError(GeometryError):
    """An array whose shape does not match the documented one."""


class DegenerateInputError(GeometryError):
    """An input that is well-shaped but geometrically degenerate (zero vector, too few points)."""


class EstimationError(GeometryError):
    """A robust estimator (RANSAC, PnP, odometry) that found no acceptable solution."""


def check_shape(name: str, array, trailing: tuple[int, ...]) -> None:
    """Raise `ShapeError` unless `array.shape` ends with `trailing` (use -1 for any size)."""
    shape = tuple(array.shape)
    ok = len(shape) >= len(trailing) and all(
        want in (-1, got)
        for want, got in zip(trailing, shape[len(shape) - len(trailing) :], strict=False)
    )
    if not ok:
        want = ", ".join("N" if w == -1 else str(w) for w in trailing)
        raise ShapeError(f"{name}: expected shape (..., {want}), got {shape}")
