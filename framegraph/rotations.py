"""Rotation matrices and every conversion between rotation representations.

Conventions
-----------
* Angles are radians; every function that takes or returns angles has
  ``degrees=False``.
* Matrices act on column vectors: ``p_a = R_a_b @ p_b`` (course notes, section A).
* Roll-pitch-yaw is about *fixed* axes, pre-multiplied:
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (ROS/URDF ``rpy``).
* Euler sequences follow scipy's rule: lowercase letters are extrinsic (fixed axes,
  applied right to left), uppercase intrinsic (moving axes, post-multiplied):
  ``"xyz"`` with angles ``(a, b, c)`` is ``Rz(c) Ry(b) Rx(a)``; ``"XYZ"`` is
  ``Rx(a) Ry(b) Rz(c)``. The notes' "Euler zyx" ``Rx(alpha) Ry(beta) Rz(theta)`` is
  the intrinsic sequence ``"XYZ"`` with angles ``(alpha, beta, theta)``
  (equivalently extrinsic ``"zyx"`` with ``(theta, beta, alpha)``).
* Gimbal lock (second angle 0 or pi for proper sequences, +-pi/2 for Tait-Bryan): the
  third angle is set to 0, the first absorbs the rotation, and a
  :class:`GimbalLockWarning` is issued. Never a NaN.
"""

from __future__ import annotations

import warnings

import numpy as np

from ._kernels import axis_angle as _axis_angle
from ._kernels import canonical as _canonical
from ._kernels import elementary as _elementary
from ._kernels import euler_from_quat as _euler_from_quat
from ._kernels import euler_matrix, orth_det
from ._kernels import from_matrix as _from_matrix
from ._kernels import from_rotvec as _quat_from_rotvec
from ._kernels import to_matrix as _to_matrix
from ._validation import (
    DEFAULT_ATOL,
    as_flag,
    as_float_array,
    as_scalar,
    broadcast,
    check_module_options,
    check_rotation,
    euler_seq,
    normalized_quat,
)
from ._validation import unit_axis as _unit_axis
from .errors import InvalidInputError

__all__ = [
    "GimbalLockWarning",
    "rot2d",
    "rot2d_homogeneous",
    "translation2d",
    "rot_x",
    "rot_y",
    "rot_z",
    "skew",
    "check_rotation",
    "rotation_residual",
    "is_rotation",
    "nearest_rotation",
    "matrix_from_rpy",
    "rpy_from_matrix",
    "matrix_from_euler",
    "euler_from_matrix",
    "matrix_from_axis_angle",
    "axis_angle_from_matrix",
    "matrix_from_rotvec",
    "rotvec_from_matrix",
    "quat_from_rotvec",
    "rotvec_from_quat",
    "quat_from_euler",
    "euler_from_quat",
    "quat_from_rpy",
    "rpy_from_quat",
]


class GimbalLockWarning(UserWarning):
    """Euler extraction met a singular configuration; the third angle was set to 0."""


def _angles(angle, degrees: bool, name: str = "angle") -> np.ndarray:
    degrees = as_flag(degrees, "degrees")
    a = as_float_array(angle, name)
    return np.deg2rad(a) if degrees else a


# --------------------------------------------------------------------------- 2D
def rot2d(theta, *, degrees: bool = False) -> np.ndarray:
    """2D rotation ``R(theta) = [[cos, -sin], [sin, cos]]``, shape ``(..., 2, 2)``.

    Examples
    --------
    >>> rot2d(90, degrees=True).round(12) @ [1.0, 0.0]
    array([0., 1.])
    """
    t = _angles(theta, degrees, "theta")
    c, s = np.cos(t), np.sin(t)
    out = np.empty(t.shape + (2, 2))
    out[..., 0, 0], out[..., 0, 1] = c, -s
    out[..., 1, 0], out[..., 1, 1] = s, c
    return out


def rot2d_homogeneous(theta, *, degrees: bool = False) -> np.ndarray:
    """The 3x3 homogeneous form of :func:`rot2d` (notes, section A)."""
    r = rot2d(theta, degrees=degrees)
    out = np.zeros(r.shape[:-2] + (3, 3))
    out[..., :2, :2] = r
    out[..., 2, 2] = 1.0
    return out


def translation2d(tx: float, ty: float) -> np.ndarray:
    """The 3x3 homogeneous translation ``[[1, 0, tx], [0, 1, ty], [0, 0, 1]]`` (section B)."""
    t = np.array([as_scalar(tx, "translation tx"), as_scalar(ty, "translation ty")])
    out = np.eye(3)
    out[:2, 2] = t
    return out


# --------------------------------------------------------------------------- elementary 3D
def rot_x(angle, *, degrees: bool = False) -> np.ndarray:
    """Rotation about x: ``[[1, 0, 0], [0, c, -s], [0, s, c]]`` (section D)."""
    return _elementary(0, _angles(angle, degrees))


def rot_y(angle, *, degrees: bool = False) -> np.ndarray:
    """Rotation about y: ``[[c, 0, s], [0, 1, 0], [-s, 0, c]]`` (section D)."""
    return _elementary(1, _angles(angle, degrees))


def rot_z(angle, *, degrees: bool = False) -> np.ndarray:
    """Rotation about z: ``[[c, -s, 0], [s, c, 0], [0, 0, 1]]`` (section D).

    Examples
    --------
    >>> rot_z(90, degrees=True).round(12)
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    return _elementary(2, _angles(angle, degrees))


def skew(v) -> np.ndarray:
    """The cross-product matrix ``[v]x`` with ``[v]x u = v x u``."""
    a = as_float_array(v, "v", last_dims=(3,))
    out = np.zeros(a.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -a[..., 2], a[..., 1]
    out[..., 1, 0], out[..., 1, 2] = a[..., 2], -a[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -a[..., 1], a[..., 0]
    return out


# --------------------------------------------------------------------------- validation
def rotation_residual(matrix) -> tuple[float, float]:
    """``(max |R^T R - I|, det R)`` of a 3x3 matrix (or the worst over a batch)."""
    R = as_float_array(matrix, "matrix", last_dims=(3, 3))
    orth, det = orth_det(R)
    if R.ndim == 2:
        return float(orth), float(det)
    k = int(np.argmax(orth.reshape(-1) + np.abs(det.reshape(-1) - 1)))
    return float(orth.reshape(-1)[k]), float(det.reshape(-1)[k])


def is_rotation(matrix, *, atol: float = DEFAULT_ATOL) -> bool:
    """Whether ``matrix`` is a rotation within ``atol`` (see :func:`check_rotation`)."""
    try:
        check_rotation(matrix, atol=atol)
    except InvalidInputError:
        return False
    return True


def nearest_rotation(matrix) -> np.ndarray:
    """The rotation closest to ``matrix`` in the Frobenius norm (SVD projection).

    For noisy calibration data: ``U diag(1, 1, det(U V^T)) V^T`` where
    ``matrix = U S V^T``; the ``det`` factor keeps the result a proper rotation.
    """
    M = as_float_array(matrix, "matrix", last_dims=(3, 3))
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    D = np.zeros(M.shape[:-2] + (3, 3))
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    return U @ D @ Vt


# --------------------------------------------------------------------------- axis-angle
def matrix_from_axis_angle(axis, angle, *, degrees: bool = False,
                           form: str = "skew") -> np.ndarray:
    """Rodrigues' rotation matrix of ``angle`` about ``axis`` (sections G and N).

    Parameters
    ----------
    axis : array_like, shape (..., 3)
        Non-zero; normalised here.
    angle : float or array_like
    form : {"skew", "outer"}
        ``"skew"``: ``R = I + sin(theta) [n]x + (1 - cos(theta)) [n]x^2`` (section N).
        ``"outer"``: ``R = cos(theta) I + (1 - cos(theta)) n n^T + sin(theta) [n]x``
        (section G; the notes print ``I`` where ``cos(theta) I`` belongs, a slip: since
        ``[n]x^2 = n n^T - I`` the two forms agree only with the cosine).

    Examples
    --------
    >>> matrix_from_axis_angle([0, 0, 1], 90, degrees=True).round(12)
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    n = _unit_axis(axis)
    t = _angles(angle, degrees)
    broadcast(("axis", n.shape[:-1]), ("angle", t.shape))
    c, s = np.cos(t)[..., None, None], np.sin(t)[..., None, None]
    K = skew(n)
    eye = np.eye(3)
    if form == "skew":
        return eye + s * K + (1.0 - c) * (K @ K)
    if form == "outer":
        return c * eye + (1.0 - c) * (n[..., :, None] * n[..., None, :]) + s * K
    raise InvalidInputError(f"form must be 'skew' or 'outer'; got {form!r}", field="form")


def axis_angle_from_matrix(matrix, *, degrees: bool = False, atol: float = DEFAULT_ATOL):
    """Unit axis and angle in ``[0, pi]`` of rotation matrices.

    The axis is the eigenvector of eigenvalue 1 (section E.4; the others are
    ``e^{+-i theta}``), computed through Shepperd's quaternion extraction rather than
    an eigen-solver, so it is exact near ``theta = 0`` and ``theta = pi``. At angle 0
    the axis is undefined and ``(1, 0, 0)`` is returned; at ``pi`` the sign of the axis
    is arbitrary (both are the same rotation).
    """
    R = check_rotation(matrix, atol=atol, name="matrix")
    axis, angle = _axis_angle(_from_matrix(R))
    return axis, (np.rad2deg(angle) if degrees else angle)


def matrix_from_rotvec(rotvec, *, degrees: bool = False) -> np.ndarray:
    """Rotation matrix of a rotation vector ``theta n`` (the zero vector is identity)."""
    v = as_float_array(rotvec, "rotvec", last_dims=(3,))
    return _to_matrix(_quat_from_rotvec(np.deg2rad(v) if degrees else v))


def rotvec_from_matrix(matrix, *, degrees: bool = False, atol: float = DEFAULT_ATOL):
    """Rotation vector ``theta n`` with ``theta`` in ``[0, pi]``."""
    R = check_rotation(matrix, atol=atol, name="matrix")
    return rotvec_from_quat(_from_matrix(R), degrees=degrees)


def quat_from_rotvec(rotvec, *, degrees: bool = False, scalar_first: bool = False):
    """Unit quaternion of a rotation vector."""
    v = as_float_array(rotvec, "rotvec", last_dims=(3,))
    q = _quat_from_rotvec(np.deg2rad(v) if degrees else v)
    return q[..., [3, 0, 1, 2]] if scalar_first else q


def rotvec_from_quat(q, *, degrees: bool = False, scalar_first: bool = False):
    """Rotation vector of quaternions (angle in ``[0, pi]``)."""
    a = as_float_array(q, "q", last_dims=(4,))
    if scalar_first:
        a = a[..., [1, 2, 3, 0]]
    a = _canonical(normalized_quat(a))
    axis, angle = _axis_angle(a)
    v = axis * angle[..., None]
    return np.rad2deg(v) if degrees else v


# --------------------------------------------------------------------------- Euler angles
def matrix_from_euler(seq: str, angles, *, degrees: bool = False) -> np.ndarray:
    """Rotation matrix from Euler angles in any of the 12 sequences.

    Parameters
    ----------
    seq : str
        Three axes, lowercase extrinsic (``"xyz"``: ``Rz(c) Ry(b) Rx(a)``) or
        uppercase intrinsic (``"XYZ"``: ``Rx(a) Ry(b) Rz(c)``).
    angles : array_like, shape (..., 3)

    Examples
    --------
    >>> import numpy as np
    >>> a = np.deg2rad([10, 20, 30])
    >>> np.allclose(matrix_from_euler("XYZ", a), rot_x(a[0]) @ rot_y(a[1]) @ rot_z(a[2]))
    True
    """
    axes, extrinsic = euler_seq(seq)
    ang = _angles(angles, degrees, "angles")
    if ang.shape[-1:] != (3,):
        raise InvalidInputError(f"angles must have shape (..., 3); got {ang.shape}",
                                field="angles")
    return euler_matrix(axes, extrinsic, ang)


def quat_from_euler(seq: str, angles, *, degrees: bool = False, scalar_first: bool = False):
    """Unit quaternion (``w >= 0``) from Euler angles; see :func:`matrix_from_euler`."""
    q = _canonical(_from_matrix(matrix_from_euler(seq, angles, degrees=degrees)))
    return q[..., [3, 0, 1, 2]] if scalar_first else q


def euler_from_quat(seq: str, q, *, degrees: bool = False, scalar_first: bool = False,
                    warn: bool = True) -> np.ndarray:
    """Euler angles of unit quaternions, directly (Bernardes & Viollet, 2022).

    The first and third angles lie in ``[-pi, pi]``; the second in ``[0, pi]`` for
    proper sequences (``"zxz"``...) and ``[-pi/2, pi/2]`` for Tait-Bryan ones. At gimbal
    lock the third angle is 0 and a :class:`GimbalLockWarning` is issued.
    """
    axes, extrinsic = euler_seq(seq)
    a = as_float_array(q, "q", last_dims=(4,))
    if scalar_first:
        a = a[..., [1, 2, 3, 0]]
    a = normalized_quat(a)
    shape = a.shape[:-1]
    out, locked = _euler_from_quat(axes, extrinsic, a.reshape(-1, 4))
    if warn and locked.any():
        warnings.warn(
            f"gimbal lock in Euler sequence {seq!r} ({int(locked.sum())} of {len(locked)} "
            "rotations): the angles are not unique; the third angle was set to 0",
            GimbalLockWarning, stacklevel=2)
    out = out.reshape(shape + (3,))
    return np.rad2deg(out) if degrees else out


def euler_from_matrix(seq: str, matrix, *, degrees: bool = False,
                      atol: float = DEFAULT_ATOL, warn: bool = True) -> np.ndarray:
    """Euler angles of rotation matrices in any of the 12 sequences.

    Inverse of :func:`matrix_from_euler`; see :func:`euler_from_quat` for the ranges
    and the gimbal-lock rule (third angle 0, :class:`GimbalLockWarning`).

    Examples
    --------
    >>> import numpy as np
    >>> R = matrix_from_euler("ZYX", [30, 20, 10], degrees=True)
    >>> euler_from_matrix("ZYX", R, degrees=True).round(9)
    array([30., 20., 10.])
    """
    R = check_rotation(matrix, atol=atol, name="matrix")
    return euler_from_quat(seq, _from_matrix(R), degrees=degrees, warn=warn)


def matrix_from_rpy(rpy, *, degrees: bool = False) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` from ``[roll, pitch, yaw]`` (fixed axes).

    Examples
    --------
    >>> import numpy as np
    >>> np.allclose(matrix_from_rpy([0.1, 0.2, 0.3]),
    ...             rot_z(0.3) @ rot_y(0.2) @ rot_x(0.1))
    True
    """
    return matrix_from_euler("xyz", _named(rpy, "rpy"), degrees=degrees)


def rpy_from_matrix(matrix, *, degrees: bool = False, atol: float = DEFAULT_ATOL,
                    warn: bool = True) -> np.ndarray:
    """``[roll, pitch, yaw]``, pitch in ``[-pi/2, pi/2]``; inverse of :func:`matrix_from_rpy`."""
    return euler_from_matrix("xyz", matrix, degrees=degrees, atol=atol, warn=warn)


def quat_from_rpy(rpy, *, degrees: bool = False, scalar_first: bool = False) -> np.ndarray:
    """Unit quaternion (``w >= 0``) of ``[roll, pitch, yaw]``: ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    return quat_from_euler("xyz", _named(rpy, "rpy"), degrees=degrees,
                           scalar_first=scalar_first)


def rpy_from_quat(q, *, degrees: bool = False, scalar_first: bool = False,
                  warn: bool = True) -> np.ndarray:
    """``[roll, pitch, yaw]`` of unit quaternions (gimbal lock: yaw 0, with a warning)."""
    return euler_from_quat("xyz", q, degrees=degrees, scalar_first=scalar_first, warn=warn)


def _named(values, name: str) -> np.ndarray:
    a = as_float_array(values, name)
    if a.shape[-1:] != (3,):
        raise InvalidInputError(f"{name} must have shape (..., 3); got {a.shape}", field=name)
    return a


check_module_options(globals(), __all__)
