"""Projection of points to pixels and back-projection of pixels to rays and plane hits.

A projection ``P = [A | b]`` (3x4, section M of the notes) maps a point ``X`` of the
frame it is expressed from to homogeneous pixels ``[u, v, s] = A X + b``; the pixel is
``(u / s, v / s)`` and ``s`` is the depth along the optical axis. A point is in front of
the camera when ``s > 0``.

Back-projection needs ``det A != 0`` (a perspective projection): the camera centre is
``C = -A^-1 b`` and the ray of pixel ``(u, v)`` is ``C + lambda A^-1 [u, v, 1]``,
``lambda > 0`` in front.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import as_batch
from .errors import NotInvertibleError
from .transform import Transform

__all__ = ["Projection", "Rays", "PlaneHits", "project", "backproject", "intersect"]


@dataclass(frozen=True)
class Projection:
    """Pixels ``(N, 2)`` (NaN where not in front), depth ``(N,)``, ``in_front (N,)``."""

    pixels: np.ndarray
    depth: np.ndarray
    in_front: np.ndarray
    time: float | None = None


@dataclass(frozen=True)
class Rays:
    """Ray origins ``(N, 3)`` (the camera centre) and unit directions ``(N, 3)``."""

    origins: np.ndarray
    directions: np.ndarray
    time: float | None = None


@dataclass(frozen=True)
class PlaneHits:
    """Intersection points ``(N, 3)`` (NaN where ``hit`` is False) and ``hit (N,)``."""

    points: np.ndarray
    hit: np.ndarray
    time: float | None = None


def project(P_image_src: Transform, points, time=None) -> Projection:
    """Project points of the source frame; rows behind the camera get NaN pixels."""
    pixels, depth = P_image_src.project(np.atleast_2d(np.asarray(points, dtype=float))
                                        if np.ndim(points) == 1 else points)
    in_front = depth > 0
    pixels = np.where(in_front[:, None], pixels, np.nan)
    return Projection(pixels, depth, in_front, time)


def _camera(P: Transform):
    m = P.matrix
    A, b = m[:, :3], m[:, 3]
    cond = float(np.linalg.cond(A))
    if not np.isfinite(cond) or cond > 1e12:
        raise NotInvertibleError(
            f"the projection's A block is singular (condition number {cond:.3g}): it is not a "
            "perspective projection and its pixels have no rays", condition=None)
    Ainv = np.linalg.inv(A)
    return Ainv, -Ainv @ b


def _rays(P: Transform, pixels) -> tuple[np.ndarray, np.ndarray]:
    px, _ = as_batch(pixels, "pixels", 2)
    Ainv, centre = _camera(P)
    d = np.empty((len(px), 3))
    d[:, :2] = px
    d[:, 2] = 1.0
    d = d @ Ainv.T
    d /= np.linalg.norm(d, axis=1)[:, None]
    return np.broadcast_to(centre, d.shape).copy(), d


def backproject(P_image_target: Transform, pixels, time=None) -> Rays:
    """Rays in the target frame of pixels ``(N, 2)``."""
    origins, dirs = _rays(P_image_target, pixels)
    return Rays(origins, dirs, time)


def intersect(P_image_target: Transform, pixels, plane_target, time=None) -> PlaneHits:
    """Where the rays of ``pixels`` meet ``plane_target`` (``[nx, ny, nz, d]`` in target)."""
    origins, dirs = _rays(P_image_target, pixels)
    plane = np.asarray(plane_target, dtype=float).reshape(4)
    n, d = plane[:3], plane[3]
    denom = dirs @ n
    num = -(origins @ n + d)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = num / denom
    hit = (np.abs(denom) > 1e-12) & (lam > 0)
    pts = origins + np.where(hit, lam, np.nan)[:, None] * dirs
    return PlaneHits(pts, hit, time)
