"""A transform acting on geometry: the array work behind :class:`Transform`'s ``apply``,
``apply_vectors``, ``apply_planes`` and ``project``.

Each function takes the transform's matrix (``(4, 4)`` or a ``(3, 4)`` projection) and,
where it matters, its :class:`~framegraph.transform.TransformKind`, and maps a trusted
float batch of rows:

* points ``(N, 3)``: ``A p + t`` in one pass (divided by ``h`` for a projective matrix),
  or homogeneous ``(N, 4)`` rows as ``T p``;
* directions ``(N, 3)``: the linear part only, ``A v``;
* planes ``[nx, ny, nz, d]`` ``(N, 4)``: ``n' = R n, d' = d - n'^T t`` for a rigid
  transform, the inverse transpose ``pi' = T^-T pi`` otherwise (section I);
* homogeneous pixels ``[u, v, s]`` to pixels ``(u/s, v/s)`` and depth ``s``.

Notes
-----
The value class keeps the public methods, their checks of the caller's arguments (shape,
kind) and the shapes of their answers; the functions here trust what they are given,
except where a check needs the arithmetic (a non-finite coordinate found in the same pass
as the product, a zero plane normal).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ._kernels import apply_affine
from ._kinds import TransformKind
from ._validation import as_float_array
from .errors import InvalidInputError
from .homogeneous import _dehomogenize

__all__ = ["map_points", "map_vectors", "map_planes", "pixels_and_depth"]


def map_points(m: np.ndarray, kind: TransformKind, p: np.ndarray,
               name: str | None = None) -> np.ndarray:
    """Points ``p`` (float ``(N, 3|4)``) mapped by ``m``; with ``name``, a non-finite
    coordinate of ``p`` is the error that names it."""
    if p.shape[1] == 4:
        if name is not None:
            as_float_array(p, name)
        return (m @ p.T).T
    out, finite = apply_affine(m, p)  # A p + t in one pass (also [A | b], projections)
    if name is not None and not finite:
        as_float_array(p, name)  # None (unchecked) or False: raises, naming the entry
    if kind is TransformKind.PROJECTIVE:
        h = p @ m[3, :3] + m[3, 3]
        out = _dehomogenize(np.concatenate([out, h[:, None]], axis=1), "transformed points")
    return out


def map_vectors(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Directions ``v`` (float ``(N, 3)``) mapped by the linear part ``A`` of ``m``."""
    return (m[:3, :3] @ v.T).T


def map_planes(m: np.ndarray, kind: TransformKind, p: np.ndarray,
               inverse: Callable[[], np.ndarray]) -> np.ndarray:
    """Planes ``p`` (float ``(N, 4)``) mapped by ``m``, their normals made unit length.

    ``inverse()`` gives the inverse matrix; it is called only when the transform is not
    rigid (so its :class:`~framegraph.errors.NotInvertibleError` is the answer then).
    """
    nrm = np.linalg.norm(p[:, :3], axis=1)
    if np.any(nrm == 0):
        row = int(np.argmax(nrm == 0))
        raise InvalidInputError(f"planes row {row} has a zero normal [0, 0, 0]; a plane "
                                "needs a non-zero normal", field="planes", index=row)
    p = p / nrm[:, None]
    if kind is TransformKind.RIGID:
        R, t = m[:3, :3], m[:3, 3]
        n2 = p[:, :3] @ R.T
        out = np.empty_like(p)
        out[:, :3] = n2
        out[:, 3] = p[:, 3] - n2 @ t
    else:
        out = p @ inverse()   # (T^-T pi)^T = pi^T T^-1
        out /= np.linalg.norm(out[:, :3], axis=1)[:, None]
    return out


def pixels_and_depth(uvs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels ``(u/s, v/s)`` and depths ``s`` of homogeneous pixels ``(N, 3)``; a row with
    ``s == 0`` gets NaN pixels."""
    s = uvs[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        pix = uvs[:, :2] / np.where(s == 0, np.nan, s)[:, None]
    return pix, s
