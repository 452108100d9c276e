"""Transform kinds: what a homogeneous matrix is, inferred or verified within a tolerance.

See :mod:`framegraph.transform` for the table of kinds. (Public as
``framegraph.TransformKind``; :mod:`framegraph.transform` re-exports everything here.)
"""

from __future__ import annotations

import math
from enum import StrEnum

import numpy as np

from ._scalar import orth_max_det
from ._validation import DEFAULT_ATOL
from .errors import InvalidTransformError

__all__ = ["TransformKind", "infer_kind"]


class TransformKind(StrEnum):
    """What a :class:`Transform` is, ordered from specific to general."""

    RIGID = "rigid"
    SIMILARITY = "similarity"
    AFFINE = "affine"
    PROJECTIVE = "projective"
    PROJECTION = "projection"

    @property
    def rank(self) -> int:
        return _RANK[self]

    def __str__(self) -> str:
        return self.value


_RANK = {TransformKind.RIGID: 0, TransformKind.SIMILARITY: 1, TransformKind.AFFINE: 2,
         TransformKind.PROJECTIVE: 3, TransformKind.PROJECTION: 4}
_SPATIAL = (TransformKind.RIGID, TransformKind.SIMILARITY, TransformKind.AFFINE)


def _parse_kind(kind) -> TransformKind | None:
    if kind is None or isinstance(kind, TransformKind):
        return kind
    try:
        return TransformKind(str(kind).lower())
    except ValueError:
        raise InvalidTransformError(
            f"kind must be one of {', '.join(k.value for k in TransformKind)}; got {kind!r}",
            field="kind", value=str(kind)) from None


def _similarity_scale(A: np.ndarray) -> float:
    """Uniform scale of ``A = s R`` (the cube root of ``det A``, sign kept)."""
    return float(np.cbrt(np.linalg.det(A)))


def _residuals(M: np.ndarray) -> dict[str, float]:
    """The numbers kind inference and verification look at: the last row's distance from
    ``0 0 0 1``, ``det A``, ``max |A^T A - I|``, ``s = cbrt(det A)`` and
    ``max |(A/s)^T (A/s) - I|``, on floats (:func:`framegraph._scalar.orth_max_det`; a
    few microseconds, where numpy's 3x3 calls cost tens)."""
    (a0, a1, a2, _), (a3, a4, a5, _), (a6, a7, a8, _), last_row = M.tolist()
    x, y, z, w = last_row
    last = max(abs(x), abs(y), abs(z), abs(w - 1.0))
    f = (a0, a1, a2, a3, a4, a5, a6, a7, a8)
    orth, det = orth_max_det(f)
    s = math.cbrt(det)
    sim = orth_max_det(tuple(v / s for v in f))[0] if s != 0 else math.inf
    return {"last_row": last, "det": det, "orth": orth, "scale": s, "sim": sim}


def infer_kind(matrix: np.ndarray, atol: float = DEFAULT_ATOL) -> TransformKind:
    """The most specific kind that ``matrix`` is within ``atol``."""
    if matrix.shape == (3, 4):
        return TransformKind.PROJECTION
    r = _residuals(matrix)
    if r["last_row"] > atol:
        return TransformKind.PROJECTIVE
    if r["det"] > 0 and r["orth"] <= atol and abs(r["det"] - 1.0) <= atol:
        return TransformKind.RIGID
    if r["det"] > 0 and r["sim"] <= atol:
        return TransformKind.SIMILARITY
    return TransformKind.AFFINE


def _verify(matrix: np.ndarray, kind: TransformKind, atol: float) -> None:
    """Raise :class:`InvalidTransformError` naming the residual if ``matrix`` is not ``kind``."""
    if kind is TransformKind.PROJECTION:
        if matrix.shape != (3, 4):
            raise InvalidTransformError(
                f"a projection must be a 3x4 matrix [A | b]; got shape {matrix.shape}",
                field="matrix", kind=kind.value)
        return
    if matrix.shape != (4, 4):
        raise InvalidTransformError(
            f"a {kind.value} transform must be a 4x4 matrix; got shape {matrix.shape}",
            field="matrix", kind=kind.value)
    if kind is TransformKind.PROJECTIVE:
        return
    r = _residuals(matrix)
    if r["last_row"] > atol:
        raise InvalidTransformError(
            f"matrix declared {kind.value} has last row {matrix[3].tolist()}; expected "
            f"[0, 0, 0, 1] within {atol:g}", field="matrix", kind=kind.value,
            residual=r["last_row"])
    if kind is TransformKind.AFFINE:
        return
    if r["det"] <= 0:
        what = "a reflection" if r["det"] < 0 else "singular"
        raise InvalidTransformError(
            f"matrix declared {kind.value} has a linear block with determinant "
            f"{r['det']:.6g} ({what}); expected > 0", field="matrix", kind=kind.value,
            determinant=r["det"])
    if kind is TransformKind.SIMILARITY:
        if r["sim"] > atol:
            raise InvalidTransformError(
                f"matrix declared similarity is not a uniform scale times a rotation: "
                f"max |A^T A / s^2 - I| = {r['sim']:.3g} (s = {r['scale']:.6g}) exceeds "
                f"tolerance {atol:g}", field="matrix", kind=kind.value, residual=r["sim"])
        return
    if r["orth"] > atol or abs(r["det"] - 1.0) > atol:
        raise InvalidTransformError(
            f"matrix declared rigid has a rotation block that is not a rotation: "
            f"max |R^T R - I| = {r['orth']:.3g}, det R = {r['det']:.6g} (tolerance "
            f"{atol:g}; use nearest_rotation() for noisy calibration data)",
            field="matrix", kind=kind.value, residual=r["orth"], determinant=r["det"])
