"""Homogeneous coordinates (course notes, "Coordonnees homogenes").

A point ``[x, y]`` (or ``[x, y, z]``) is ``[h x, h y, h]`` (``[h x, h y, h z, h]``) for
any ``h != 0``; back to real coordinates by dividing by ``h``. A row with ``h = 0`` is a
point at infinity, i.e. a direction: transforms act on it through their linear part
only, and it has no real coordinates (:class:`~framegraph.errors.PointAtInfinityError`).
"""

from __future__ import annotations

import numpy as np

from ._validation import as_float_array, as_scalar
from .errors import InvalidInputError, PointAtInfinityError

__all__ = ["to_homogeneous", "from_homogeneous", "transform_points_2d"]


def to_homogeneous(points, *, h: float = 1.0) -> np.ndarray:
    """Append a homogeneous coordinate: ``(..., d) -> (..., d + 1)`` as ``[h p, h]``.

    Parameters
    ----------
    points : array_like, shape (d,) or (N, d)
        Real coordinates, ``d`` = 2 or 3.
    h : float
        The homogeneous scale (``h = 0`` turns the rows into directions).

    Examples
    --------
    >>> to_homogeneous([[1.0, 2.0, 3.0]])
    array([[1., 2., 3., 1.]])
    """
    p = as_float_array(points, "points")
    if p.ndim not in (1, 2) or p.shape[-1] not in (2, 3):
        raise InvalidInputError(f"points must have shape (N, 2) or (N, 3); got {p.shape}",
                                field="points", shape=list(p.shape))
    h = as_scalar(h, "h")
    scale = h if h != 0 else 1.0
    out = np.empty(p.shape[:-1] + (p.shape[-1] + 1,))
    out[..., :-1] = p * scale
    out[..., -1] = h
    return out


def from_homogeneous(points) -> np.ndarray:
    """Divide by the last coordinate: ``(..., d + 1) -> (..., d)``.

    Raises :class:`PointAtInfinityError` naming the first row with ``h = 0``.

    Examples
    --------
    >>> from_homogeneous([[2.0, 4.0, 6.0, 2.0]])
    array([[1., 2., 3.]])
    """
    p = as_float_array(points, "points")
    if p.ndim not in (1, 2) or p.shape[-1] not in (3, 4):
        raise InvalidInputError(
            f"homogeneous points must have shape (N, 3) or (N, 4); got {p.shape}",
            field="points", shape=list(p.shape))
    return _dehomogenize(p)


def _dehomogenize(p: np.ndarray, name: str = "points") -> np.ndarray:
    h = p[..., -1]
    zero = h == 0
    if np.any(zero):
        row = int(np.argmax(zero.reshape(-1)))
        raise PointAtInfinityError(
            f"{name} row {row} has h = 0: it is a point at infinity (a direction) and has "
            "no real coordinates", field=name, index=row)
    return p[..., :-1] / h[..., None]


def transform_points_2d(matrix, points) -> np.ndarray:
    """Apply a 3x3 homogeneous 2D transform to points ``(N, 2)`` (or ``(N, 3)`` homogeneous).

    Examples
    --------
    >>> from framegraph.rotations import rot2d_homogeneous
    >>> transform_points_2d(rot2d_homogeneous(90, degrees=True), [[1.0, 0.0]]).round(12)
    array([[0., 1.]])
    """
    M = as_float_array(matrix, "matrix", last_dims=(3, 3))
    if M.shape != (3, 3):
        raise InvalidInputError(f"matrix must have shape (3, 3); got {M.shape}",
                                field="matrix")
    p = as_float_array(points, "points")
    if p.ndim not in (1, 2) or p.shape[-1] not in (2, 3):
        raise InvalidInputError(f"points must have shape (N, 2) or (N, 3); got {p.shape}",
                                field="points", shape=list(p.shape))
    if p.shape[-1] == 3:
        return p @ M.T
    out = p @ M[:2, :2].T + M[:2, 2]
    if not (M[2, 0] == 0 and M[2, 1] == 0 and M[2, 2] == 1):
        h = p @ M[2, :2] + M[2, 2]
        out = _dehomogenize(np.concatenate([out, h[..., None]], axis=-1))
    return out
