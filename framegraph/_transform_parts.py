"""Matrices from parts: the checks and arithmetic behind :class:`Transform`'s constructors.

A rigid or similarity transform is built from three parts: a rotation (a 3x3 matrix, a
quaternion, roll-pitch-yaw, Euler angles, an axis and angle, or a rotation vector), a
translation and a uniform scale. The functions here validate each part, naming the
argument a caller gave (``"rotation"``, ``"quaternion"``, ``"rpy"``, ...), turn a rotation
in any representation into its 3x3 matrix ``R``, and assemble ``[s R t; 0 1]`` with its
kind; :func:`scaling_matrix` and :func:`pinhole_matrix` build the two constructors'
matrices that are not made of those parts.

Notes
-----
The value class :class:`~framegraph.transform.Transform` keeps the public constructors
(``from_quaternion``, ``from_rpy``, ...), their signatures and their docstrings; each one
hands its arguments to a function here and wraps the result without further checks.
The order of the checks is the constructors' own: the rotation first, then the scale and
the translation, then the declared kind.
"""

from __future__ import annotations

import math

import numpy as np

from ._kinds import TransformKind, _parse_kind
from ._scalar import quat_to_flat9
from ._validation import as_float_array, as_scalar
from ._validation import check_unit_quat as _check_unit
from .errors import InvalidInputError, InvalidTransformError
from .quaternion import Quaternion
from .rotations import (
    check_rotation,
    matrix_from_axis_angle,
    matrix_from_euler,
    matrix_from_rotvec,
)

__all__ = ["spatial_matrix", "rotation_from_matrix", "rotation_from_quaternion",
           "rotation_from_rpy", "rotation_from_euler", "rotation_from_axis_angle",
           "rotation_from_rotvec", "scaling_matrix", "pinhole_matrix"]


def spatial_matrix(R: np.ndarray, translation, scale, kind=None
                   ) -> tuple[np.ndarray, TransformKind]:
    """``[s R t; 0 1]`` and its kind (rigid when ``s == 1``, else similarity).

    ``translation`` None is the zero vector; a declared ``kind`` more specific than the
    scale allows, or a projection, is an :class:`InvalidTransformError`.
    """
    s = as_scalar(scale, "scale", positive=True)
    t = np.zeros(3) if translation is None else as_float_array(
        translation, "translation", last_dims=(3,))
    if t.shape != (3,):
        raise InvalidInputError(f"translation must have shape (3,); got {t.shape}",
                                field="translation")
    m = np.eye(4)
    m[:3, :3] = s * R
    m[:3, 3] = t
    if not np.isfinite(m).all():  # e.g. a rotation vector whose norm overflows
        raise InvalidTransformError(
            "the rotation (or scale) is not finite: an angle or rotation vector too large "
            f"to represent (rotation block {np.round(m[:3, :3], 6).tolist()})",
            field="rotation")
    inferred = TransformKind.RIGID if s == 1.0 else TransformKind.SIMILARITY
    k = _parse_kind(kind)
    if k is not None and k.rank < inferred.rank:
        raise InvalidTransformError(
            f"kind {k.value} was declared but scale = {s:g} makes a similarity",
            field="kind", value=k.value)
    if k is TransformKind.PROJECTION:
        raise InvalidTransformError("a rotation and translation cannot make a projection",
                                    field="kind", value=k.value)
    return m, k or inferred


def rotation_from_matrix(rotation, atol: float) -> np.ndarray:
    """A 3x3 rotation matrix, validated within ``atol``."""
    R = check_rotation(rotation, atol=atol, name="rotation")
    if R.shape != (3, 3):
        raise InvalidTransformError(f"rotation must have shape (3, 3); got {R.shape}",
                                    field="rotation")
    return R


def rotation_from_quaternion(quaternion, scalar_first: bool, unit_atol: float) -> np.ndarray:
    """The rotation matrix of a quaternion (``Quaternion`` or ``[x, y, z, w]``).

    Off unit norm by more than ``unit_atol``: an error; within it, normalised.
    """
    if isinstance(quaternion, Quaternion):
        q = quaternion.as_array()
    else:
        q = as_float_array(quaternion, "quaternion")
        if q.shape != (4,):
            raise InvalidInputError(f"quaternion must have shape (4,); got {q.shape}",
                                    field="quaternion")
        if scalar_first:
            q = q[[1, 2, 3, 0]]
    x, y, z, w = q.tolist()
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not abs(n - 1.0) <= unit_atol:
        _check_unit(q, unit_atol)  # raises, naming the norm
    if n == 0.0:
        raise InvalidInputError("the zero quaternion is no rotation", field="quaternion")
    return np.array(quat_to_flat9(x / n, y / n, z / n, w / n)).reshape(3, 3)


def rotation_from_rpy(rpy, degrees: bool) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` of ``[roll, pitch, yaw]`` (fixed axes)."""
    a = as_float_array(rpy, "rpy")
    if a.shape != (3,):
        raise InvalidInputError(f"rpy must have shape (3,); got {a.shape}", field="rpy")
    return matrix_from_euler("xyz", a, degrees=degrees)


def rotation_from_euler(seq: str, angles, degrees: bool) -> np.ndarray:
    """The rotation of Euler ``angles`` in sequence ``seq`` (scipy's rule for the case)."""
    a = as_float_array(angles, "angles")
    if a.shape != (3,):
        raise InvalidInputError(f"angles must have shape (3,); got {a.shape}",
                                field="angles")
    return matrix_from_euler(seq, a, degrees=degrees)


def rotation_from_axis_angle(axis, angle, degrees: bool) -> np.ndarray:
    """The rotation of ``angle`` about ``axis`` (non-zero, normalised by the kernel)."""
    ang = as_scalar(angle, "angle")
    axis = as_float_array(axis, "axis")
    if axis.shape != (3,):
        raise InvalidInputError(f"axis must have shape (3,); got {axis.shape}",
                                field="axis")
    return matrix_from_axis_angle(axis, ang, degrees=degrees)


def rotation_from_rotvec(rotvec, degrees: bool) -> np.ndarray:
    """The rotation of a rotation vector ``theta n``."""
    v = as_float_array(rotvec, "rotvec")
    if v.shape != (3,):
        raise InvalidInputError(f"rotvec must have shape (3,); got {v.shape}",
                                field="rotvec")
    return matrix_from_rotvec(v, degrees=degrees)


def scaling_matrix(sx, sy, sz) -> np.ndarray:
    """``diag(sx, sy, sz, 1)``; ``sy`` and ``sz`` None repeat ``sx`` (uniform)."""
    sy = sx if sy is None else sy
    sz = sx if sz is None else sz
    s = [as_scalar(sx, "scale sx"), as_scalar(sy, "scale sy"), as_scalar(sz, "scale sz")]
    return np.diag([*s, 1.0])


def pinhole_matrix(fx, fy, cx, cy, skew) -> np.ndarray:
    """The 3x4 ``[K | 0]`` with ``K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]``."""
    fx = as_scalar(fx, "fx", positive=True)
    fy = as_scalar(fy, "fy", positive=True)
    m = np.zeros((3, 4))
    m[0, :3] = [fx, as_scalar(skew, "skew"), as_scalar(cx, "cx")]
    m[1, 1:3] = [fy, as_scalar(cy, "cy")]
    m[2, 2] = 1.0
    return m
