"""The quaternion batch functions on ``(..., 4)`` arrays (public as
:mod:`framegraph.quaternion`, which adds the :class:`Quaternion` value type).

The conventions are :mod:`framegraph.quaternion`'s: ``[x, y, z, w]`` unless
``scalar_first=True``, Hamilton's product, ``|q| = sqrt(q . q)``, canonical ``w >= 0``.
The kernels behind them are in :mod:`framegraph._kernels`.
"""

from __future__ import annotations

import numpy as np

from ._kernels import axis_angle as _axis_angle
from ._kernels import canonical as _canonical
from ._kernels import from_axis_angle as _from_axis_angle
from ._kernels import from_matrix as _from_matrix
from ._kernels import multiply as _mul
from ._kernels import rotate as _rotate
from ._kernels import slerp as _slerp
from ._kernels import to_matrix as _to_matrix
from ._kernels import to_matrix_symmetric as _to_matrix_symmetric
from ._validation import (
    DEFAULT_ATOL,
    as_flag,
    as_float_array,
    as_tolerance,
    broadcast,
    check_module_options,
    check_rotation,
    normalized_quat,
)
from ._validation import check_unit_quat as _check_unit
from ._validation import unit_axis as _unit_axis
from .errors import InvalidInputError

__all__ = [
    "quat_multiply",
    "quat_conjugate",
    "quat_inverse",
    "quat_dot",
    "quat_norm",
    "quat_normalize",
    "quat_is_unit",
    "quat_rotate",
    "quat_power",
    "quat_slerp",
    "quat_canonical",
    "quat_angle",
    "quat_from_matrix",
    "matrix_from_quat",
    "quat_from_axis_angle",
    "axis_angle_from_quat",
]




# --------------------------------------------------------------------------- ordering
def _in(q, scalar_first: bool, name: str = "q") -> np.ndarray:
    scalar_first = as_flag(scalar_first, "scalar_first")
    arr = as_float_array(q, name, last_dims=(4,))
    return arr[..., [1, 2, 3, 0]] if scalar_first else arr


def _out(q: np.ndarray, scalar_first: bool) -> np.ndarray:
    scalar_first = as_flag(scalar_first, "scalar_first")
    return q[..., [3, 0, 1, 2]] if scalar_first else q


# --------------------------------------------------------------------------- public batch API
def quat_multiply(p, q, *, scalar_first: bool = False) -> np.ndarray:
    """Hamilton product ``p q`` of quaternions, batched over leading dimensions.

    Parameters
    ----------
    p, q : array_like, shape (..., 4)
        Quaternions ``[x, y, z, w]`` (or ``[w, x, y, z]`` with ``scalar_first=True``).

    Returns
    -------
    ndarray, shape (..., 4)
        ``v3 = w1 v2 + w2 v1 + v1 x v2``, ``w3 = w1 w2 - v1 . v2``.

    Examples
    --------
    >>> import numpy as np
    >>> i, j = [1, 0, 0, 0], [0, 1, 0, 0]
    >>> quat_multiply(i, j)          # i j = k
    array([0., 0., 1., 0.])
    >>> quat_multiply(j, i)          # j i = -k: not commutative
    array([ 0.,  0., -1.,  0.])
    """
    a, b = _in(p, scalar_first, "p"), _in(q, scalar_first, "q")
    try:
        np.broadcast_shapes(a.shape, b.shape)
    except ValueError:
        raise InvalidInputError(f"p and q must broadcast together; got shapes {a.shape} and "
                                f"{b.shape}", field="q") from None
    return _out(_mul(a, b), scalar_first)


def quat_conjugate(q, *, scalar_first: bool = False) -> np.ndarray:
    """Conjugate ``q* = [-v, w]`` (the inverse of a unit quaternion)."""
    a = _in(q, scalar_first).copy()
    a[..., :3] *= -1.0
    return _out(a, scalar_first)


def quat_inverse(q, *, scalar_first: bool = False) -> np.ndarray:
    """Inverse ``q^-1 = q* / |q|^2``, valid for any non-zero quaternion."""
    a = _in(q, scalar_first)
    n2 = np.einsum("...i,...i->...", a, a)
    if np.any(n2 == 0):
        raise InvalidInputError("the zero quaternion has no inverse", field="q")
    c = a.copy()
    c[..., :3] *= -1.0
    return _out(c / n2[..., None], scalar_first)


def quat_dot(p, q) -> np.ndarray:
    """Dot product ``p . q = p_w q_w + p_v . q_v`` (order-independent)."""
    a = as_float_array(p, "p", last_dims=(4,))
    b = as_float_array(q, "q", last_dims=(4,))
    broadcast(("p", a.shape[:-1]), ("q", b.shape[:-1]))
    return np.einsum("...i,...i->...", a, b)


def quat_norm(q) -> np.ndarray:
    """Norm ``|q| = sqrt(q . q)`` (the notes' ``q . q`` is its square)."""
    a = as_float_array(q, "q", last_dims=(4,))
    return np.sqrt(np.einsum("...i,...i->...", a, a))


def quat_normalize(q) -> np.ndarray:
    """``q / |q|``; the zero quaternion is an error (order-independent)."""
    return normalized_quat(as_float_array(q, "q", last_dims=(4,)))


def quat_is_unit(q, *, atol: float = DEFAULT_ATOL) -> np.ndarray:
    """Whether ``| |q| - 1 | <= atol`` (order-independent)."""
    return np.abs(quat_norm(q) - 1.0) <= as_tolerance(atol)


def quat_canonical(q, *, scalar_first: bool = False) -> np.ndarray:
    """The representative of ``{q, -q}`` with ``w >= 0`` (ties broken on x, then y, z)."""
    return _out(_canonical(_in(q, scalar_first)), scalar_first)


def quat_rotate(q, vectors, *, scalar_first: bool = False) -> np.ndarray:
    """Rotate vectors by unit quaternions: ``N' = q N q^-1``, vectorised.

    Parameters
    ----------
    q : array_like, shape (4,) or (N, 4)
        Unit quaternions (normalised here if they are not).
    vectors : array_like, shape (3,) or (N, 3)

    Examples
    --------
    >>> import numpy as np
    >>> q = [0, 0, np.sqrt(0.5), np.sqrt(0.5)]      # 90 degrees about z
    >>> quat_rotate(q, [1.0, 0.0, 0.0]).round(12)
    array([0., 1., 0.])
    """
    a = quat_normalize(_in(q, scalar_first))
    v = as_float_array(vectors, "vectors", last_dims=(3,))
    broadcast(("q", a.shape[:-1]), ("vectors", v.shape[:-1]))
    return _rotate(a, v)


def quat_power(q, n, *, scalar_first: bool = False) -> np.ndarray:
    """Power ``q^n`` for real ``n``: a rotation by ``n theta`` about the same axis.

    For a quaternion of norm ``r``, ``q^n = r^n [sin(n phi) u, cos(n phi)]`` where
    ``q = r [sin(phi) u, cos(phi)]`` with ``phi`` in ``[0, pi]`` (the principal branch).
    For integer ``n`` this equals the ``n``-fold product exactly (up to rounding); for
    ``q = -1`` and non-integer ``n`` the axis is undefined and ``(1, 0, 0)`` is used.
    """
    a = _in(q, scalar_first)
    n = np.asarray(as_float_array(n, "n"))
    broadcast(("q", a.shape[:-1]), ("n", n.shape))
    r = np.sqrt(np.einsum("...i,...i->...", a, a))
    if np.any(r == 0) and np.any(n <= 0):
        raise InvalidInputError("the zero quaternion has no non-positive power", field="q")
    v = a[..., :3]
    s = np.linalg.norm(v, axis=-1)
    phi = np.arctan2(s, a[..., 3])
    safe = s > 0
    u = np.where(safe[..., None], v / np.where(safe, s, 1.0)[..., None], np.array([1., 0, 0]))
    rn = np.where(r > 0, r, 1.0) ** n * (r > 0)
    out = np.empty(np.broadcast_shapes(a.shape[:-1], n.shape) + (4,))
    out[..., :3] = (rn * np.sin(n * phi))[..., None] * u
    out[..., 3] = rn * np.cos(n * phi)
    return _out(out, scalar_first)


def quat_slerp(q0, q1, t, *, shortest: bool = True, scalar_first: bool = False) -> np.ndarray:
    """Spherical linear interpolation between unit quaternions.

    ``slerp(q0, q1, t) = q0 (q0^-1 q1)^t``: constant angular speed, ``t = 0`` gives
    ``q0`` and ``t = 1`` gives ``q1``. With ``shortest=True`` (default) ``q1`` is
    replaced by ``-q1`` when ``q0 . q1 < 0``, so the path is the short arc between the
    two *rotations*.

    Parameters
    ----------
    q0, q1 : array_like, shape (..., 4)
    t : float or array_like
        Broadcast against the leading dimensions.
    """
    a = quat_normalize(_in(q0, scalar_first, "q0"))
    b = quat_normalize(_in(q1, scalar_first, "q1"))
    t = np.asarray(as_float_array(t, "t"))
    broadcast(("q0", a.shape[:-1]), ("q1", b.shape[:-1]), ("t", t.shape))
    return _out(_slerp(a, b, t, shortest), scalar_first)


def quat_angle(p, q, *, degrees: bool = False, scalar_first: bool = False) -> np.ndarray:
    """Angle, in ``[0, pi]`` (``[0, 180]`` with degrees), of the rotation taking ``p`` to ``q``.

    Sign-invariant: ``quat_angle(p, -p) == 0``.
    """
    a = quat_normalize(_in(p, scalar_first, "p"))
    b = quat_normalize(_in(q, scalar_first, "q"))
    d = np.abs(np.einsum("...i,...i->...", a, b))
    # 2 atan2(|p^-1 q|_v, |p . q|) is accurate near 0 unlike 2 acos(|p . q|)
    rel = _mul(np.concatenate([-a[..., :3], a[..., 3:]], axis=-1), b)
    angle = 2.0 * np.arctan2(np.linalg.norm(rel[..., :3], axis=-1), d)
    return np.rad2deg(angle) if degrees else angle


def quat_from_matrix(matrix, *, scalar_first: bool = False, atol: float = DEFAULT_ATOL):
    """Unit quaternion (canonical, ``w >= 0``) of rotation matrices ``(..., 3, 3)``.

    The matrix is validated (orthonormal, ``det = +1`` within ``atol``).
    """
    R = check_rotation(matrix, atol=atol, name="matrix")
    return _out(_canonical(_from_matrix(R)), scalar_first)


def matrix_from_quat(q, *, scalar_first: bool = False, form: str = "rodrigues",
                     unit_atol: float = DEFAULT_ATOL) -> np.ndarray:
    """Rotation matrix of unit quaternions, ``R(q) = I + 2 w [v]x + 2 [v]x^2``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Quaternions within ``unit_atol`` of unit length.
    form : {"rodrigues", "symmetric"}
        The notes give two equal forms: diagonal ``1 - 2 (y^2 + z^2)`` ("rodrigues")
        or ``x^2 + w^2 - y^2 - z^2`` ("symmetric"); equal for unit quaternions.

    Examples
    --------
    >>> import numpy as np
    >>> matrix_from_quat([0, 0, np.sqrt(0.5), np.sqrt(0.5)]).round(12)
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    if form == "rodrigues":
        # NaN and inf show in |q|^2, which the kernel computes anyway: check that instead
        # of making a pass of its own, and on failure give the detailed error
        a = as_float_array(q, "q", last_dims=(4,), finite=False)
        a = a[..., [1, 2, 3, 0]] if scalar_first else a
        norm2 = np.empty(a.shape[:-1])
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            out = _to_matrix(a, norm2)
        # unit check on the |q|^2 the kernel computed: |q| in [1 - atol, 1 + atol]
        if norm2.size and not ((1.0 - unit_atol) ** 2 <= norm2.min()
                               and norm2.max() <= (1.0 + unit_atol) ** 2):
            _check_unit(as_float_array(a, "q"), unit_atol)
        return out
    a = _in(q, scalar_first)
    _check_unit(a, unit_atol)
    if form == "symmetric":
        return _to_matrix_symmetric(a / np.linalg.norm(a, axis=-1, keepdims=True))
    raise InvalidInputError(f"form must be 'rodrigues' or 'symmetric'; got {form!r}",
                            field="form")


def quat_from_axis_angle(axis, angle, *, degrees: bool = False,
                         scalar_first: bool = False) -> np.ndarray:
    """``q = [sin(theta/2) n, cos(theta/2)]`` for a rotation of ``angle`` about ``axis``.

    ``axis`` need not be unit length (it is normalised) but must be non-zero.
    """
    n = _unit_axis(axis)
    ang = as_float_array(angle, "angle")
    broadcast(("axis", n.shape[:-1]), ("angle", ang.shape))
    if degrees:
        ang = np.deg2rad(ang)
    return _out(_from_axis_angle(n, ang), scalar_first)


def axis_angle_from_quat(q, *, degrees: bool = False, scalar_first: bool = False):
    """Unit axis and angle in ``[0, pi]`` (``[0, 180]`` with degrees) of quaternions.

    At angle 0 the axis is undefined; ``(1, 0, 0)`` is returned.
    """
    a = quat_normalize(_in(q, scalar_first))
    axis, angle = _axis_angle(a)
    return axis, (np.rad2deg(angle) if degrees else angle)


check_module_options(globals(), __all__)
