"""Quaternions: batch kernels on ``(..., 4)`` arrays and the :class:`Quaternion` value type.

Conventions (stated once, visible at every interface)
-----------------------------------------------------
* Component order is ``[x, y, z, w]`` (scalar last, as in the course notes, scipy and
  ROS). Every function where quaternions enter or leave takes ``scalar_first=False``;
  pass ``scalar_first=True`` for ``[w, x, y, z]`` (Eigen's constructor, pytransform3d).
* The product is Hamilton's, exactly as in the notes (section N)::

      v3 = w1 v2 + w2 v1 + v1 x v2,     w3 = w1 w2 - v1 . v2

  so ``R(p q) = R(p) R(q)``: the product composes rotations like matrices do.
* The norm is ``|q| = sqrt(q . q)``. The notes write ``|q| = q . q``, which is the
  *squared* norm; the two agree only for unit quaternions.
* ``q`` and ``-q`` are one rotation (the double cover). The canonical form has
  ``w >= 0``.
"""

from __future__ import annotations

from numbers import Real

import numpy as np

from ._kernels import axis_angle as _axis_angle  # noqa: F401 (consistency.py's import)
from ._kernels import canonical as _canonical
from ._kernels import from_matrix as _from_matrix
from ._kernels import multiply as _mul
from ._kernels import rotate as _rotate
from ._quat_batch import (
    _in,
    _out,
    axis_angle_from_quat,
    matrix_from_quat,
    quat_angle,
    quat_canonical,
    quat_conjugate,
    quat_dot,
    quat_from_axis_angle,
    quat_from_matrix,
    quat_inverse,
    quat_is_unit,
    quat_multiply,
    quat_norm,
    quat_normalize,
    quat_power,
    quat_rotate,
    quat_slerp,
)
from ._scalar import quat_from_rows as _quat_from_rows  # noqa: F401 (history.py's import)
from ._validation import DEFAULT_ATOL, as_float_array, as_scalar, check_class_options
from ._validation import check_unit_quat as _check_unit
from .errors import InvalidInputError
from .rotations import matrix_from_euler, matrix_from_rpy, quat_from_rotvec

__all__ = [
    "Quaternion",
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




# --------------------------------------------------------------------------- value type
@check_class_options
class Quaternion:
    """An immutable quaternion ``x i + y j + z k + w``.

    Parameters
    ----------
    x, y, z, w : float
        Components; the constructor takes them by name or in the order ``x, y, z, w``
        (scalar last). Use :meth:`from_array` with ``scalar_first=True`` for
        ``[w, x, y, z]`` data.

    Notes
    -----
    ``*`` is the Hamilton product (or scaling by a real number); ``**`` the power
    ``q^n``; ``==`` compares components exactly (use :meth:`isclose` for tolerance
    and for the double cover ``q ~ -q``).

    Examples
    --------
    >>> import numpy as np
    >>> q = Quaternion.from_axis_angle([0, 0, 1], 90, degrees=True)
    >>> q.rotate([1.0, 0.0, 0.0]).round(12)
    array([0., 1., 0.])
    >>> (q ** 2).isclose(Quaternion.from_axis_angle([0, 0, 1], np.pi))
    True
    """

    __slots__ = ("_q",)

    def __init__(self, x: float = 0.0, y: float = 0.0, z: float = 0.0, w: float = 1.0):
        q = as_float_array([x, y, z, w], "quaternion")
        if q.shape != (4,):
            raise InvalidInputError("Quaternion takes four scalars x, y, z, w; got shape "
                                    f"{q.shape}", field="quaternion")
        q.setflags(write=False)
        self._q = q

    # construction ------------------------------------------------------------------
    @classmethod
    def _trusted(cls, q: np.ndarray) -> Quaternion:
        obj = cls.__new__(cls)
        q = np.array(q, dtype=np.float64)
        q.setflags(write=False)
        obj._q = q
        return obj

    @classmethod
    def identity(cls) -> Quaternion:
        """The identity rotation ``[0, 0, 0, 1]``."""
        return cls(0.0, 0.0, 0.0, 1.0)

    @classmethod
    def from_array(cls, array, *, scalar_first: bool = False) -> Quaternion:
        """From a length-4 array, ``[x, y, z, w]`` unless ``scalar_first=True``."""
        arr = as_float_array(array, "quaternion")
        if arr.shape != (4,):
            raise InvalidInputError(f"quaternion must have shape (4,); got {arr.shape}",
                                    field="quaternion")
        return cls._trusted(_in(arr, scalar_first, "quaternion"))

    @classmethod
    def from_matrix(cls, matrix, *, atol: float = DEFAULT_ATOL) -> Quaternion:
        """The unit quaternion (``w >= 0``) of a 3x3 rotation matrix."""
        m = as_float_array(matrix, "matrix", last_dims=(3, 3))
        if m.shape != (3, 3):
            raise InvalidInputError(f"matrix must have shape (3, 3); got {m.shape}",
                                    field="matrix")
        return cls._trusted(quat_from_matrix(m, atol=atol))

    @classmethod
    def from_axis_angle(cls, axis, angle: float, *, degrees: bool = False) -> Quaternion:
        """``[sin(theta/2) n, cos(theta/2)]``."""
        axis = as_float_array(axis, "axis")
        if axis.shape != (3,):
            raise InvalidInputError(f"axis must have shape (3,); got {axis.shape}",
                                    field="axis")
        return cls._trusted(quat_from_axis_angle(axis, as_scalar(angle, "angle"),
                                                 degrees=degrees))

    @classmethod
    def from_rotvec(cls, rotvec, *, degrees: bool = False) -> Quaternion:
        """From a rotation vector (axis times angle)."""
        return cls._trusted(quat_from_rotvec(_one(rotvec, "rotvec"), degrees=degrees))

    @classmethod
    def from_rpy(cls, rpy, *, degrees: bool = False) -> Quaternion:
        """From roll, pitch, yaw about fixed axes: ``Rz(yaw) Ry(pitch) Rx(roll)``."""
        m = matrix_from_rpy(_one(rpy, "rpy"), degrees=degrees)
        return cls._trusted(_canonical(_from_matrix(m)))

    @classmethod
    def from_euler(cls, seq: str, angles, *, degrees: bool = False) -> Quaternion:
        """From Euler angles (scipy's rule: lowercase extrinsic, uppercase intrinsic)."""
        m = matrix_from_euler(seq, _one(angles, "angles"), degrees=degrees)
        return cls._trusted(_canonical(_from_matrix(m)))

    # components ----------------------------------------------------------------------
    x = property(lambda self: float(self._q[0]), doc="First vector component.")
    y = property(lambda self: float(self._q[1]), doc="Second vector component.")
    z = property(lambda self: float(self._q[2]), doc="Third vector component.")
    w = property(lambda self: float(self._q[3]), doc="Scalar component.")

    @property
    def vector(self) -> np.ndarray:
        """The vector part ``[x, y, z]`` (a copy)."""
        return self._q[:3].copy()

    def as_array(self, *, scalar_first: bool = False) -> np.ndarray:
        """``[x, y, z, w]`` (or ``[w, x, y, z]``), a copy."""
        return _out(self._q.copy(), scalar_first)

    def as_dict(self) -> dict[str, float]:
        """``{"x", "y", "z", "w"}``: the wire form, whose order is never guessed."""
        return {"x": self.x, "y": self.y, "z": self.z, "w": self.w}

    # algebra ---------------------------------------------------------------------------
    def __mul__(self, other):
        if isinstance(other, Quaternion):
            return Quaternion._trusted(_mul(self._q, other._q))
        if isinstance(other, Real):
            return Quaternion._trusted(self._q * as_scalar(other, "factor"))
        return NotImplemented

    def __rmul__(self, other):
        if isinstance(other, Real):
            return Quaternion._trusted(self._q * as_scalar(other, "factor"))
        return NotImplemented

    def __neg__(self) -> Quaternion:
        return Quaternion._trusted(-self._q)

    def __pow__(self, n) -> Quaternion:
        if not isinstance(n, Real):
            return NotImplemented
        return Quaternion._trusted(quat_power(self._q, as_scalar(n, "n")))

    def __eq__(self, other) -> bool:
        if not isinstance(other, Quaternion):
            return NotImplemented
        return bool(np.array_equal(self._q, other._q))

    def __hash__(self) -> int:
        return hash(self._q.tobytes())

    def conjugate(self) -> Quaternion:
        """``q* = [-v, w]``."""
        return Quaternion._trusted(quat_conjugate(self._q))

    def inverse(self) -> Quaternion:
        """``q* / |q|^2`` (also for non-unit quaternions)."""
        return Quaternion._trusted(quat_inverse(self._q))

    def dot(self, other: Quaternion) -> float:
        """``p . q = p_w q_w + p_v . q_v``."""
        return float(np.dot(self._q, _other(other)._q))

    def norm(self) -> float:
        """``sqrt(q . q)`` (the notes' ``q . q`` is the squared norm)."""
        return float(np.sqrt(np.dot(self._q, self._q)))

    def normalized(self) -> Quaternion:
        """``q / |q|``."""
        return Quaternion._trusted(quat_normalize(self._q))

    def is_unit(self, *, atol: float = DEFAULT_ATOL) -> bool:
        """Whether ``| |q| - 1 | <= atol``."""
        return bool(abs(self.norm() - 1.0) <= atol)

    def canonical(self) -> Quaternion:
        """The sign with ``w >= 0`` (same rotation)."""
        return Quaternion._trusted(_canonical(self._q))

    # rotations -------------------------------------------------------------------------
    def to_matrix(self, *, form: str = "rodrigues") -> np.ndarray:
        """The 3x3 rotation matrix (requires a unit quaternion within 1e-6)."""
        return matrix_from_quat(self._q, form=form)

    def to_axis_angle(self, *, degrees: bool = False) -> tuple[np.ndarray, float]:
        """Unit axis and angle in ``[0, pi]``."""
        axis, angle = axis_angle_from_quat(self._q, degrees=degrees)
        return axis, float(angle)

    def rotate(self, points) -> np.ndarray:
        """Rotate points ``(3,)`` or ``(N, 3)`` by ``q N q^-1`` (vectorised)."""
        self._require_unit()
        return _rotate(self._q, as_float_array(points, "points", last_dims=(3,)))

    def rotate_by_conjugation(self, point) -> np.ndarray:
        """The notes' literal ``q [N, 0] q^-1`` for one point (reference for ``rotate``)."""
        p = as_float_array(point, "point", last_dims=(3,))
        if p.shape != (3,):
            raise InvalidInputError(f"point must have shape (3,); got {p.shape}", field="point")
        pq = np.concatenate([p, [0.0]])
        return _mul(_mul(self._q, pq), quat_inverse(self._q))[:3]

    def slerp(self, other: Quaternion, t: float) -> Quaternion:
        """Shortest-arc interpolation: ``t = 0`` is ``self``, ``t = 1`` is ``other``."""
        return Quaternion._trusted(quat_slerp(self._q, _other(other)._q, as_scalar(t, "t")))

    def angle_to(self, other: Quaternion, *, degrees: bool = False) -> float:
        """Angle of the rotation between ``self`` and ``other``, in ``[0, pi]``."""
        a = float(quat_angle(self._q, _other(other)._q))
        return float(np.rad2deg(a)) if degrees else a

    def isclose(self, other: Quaternion, *, atol: float = DEFAULT_ATOL,
                rotation: bool = True) -> bool:
        """Component-wise closeness; with ``rotation=True`` ``q`` and ``-q`` match."""
        other = _other(other)
        if np.allclose(self._q, other._q, rtol=0, atol=atol):
            return True
        return bool(rotation and np.allclose(self._q, -other._q, rtol=0, atol=atol))

    def _require_unit(self) -> None:
        _check_unit(self._q, DEFAULT_ATOL)

    def __repr__(self) -> str:
        return f"Quaternion(x={self.x:.9g}, y={self.y:.9g}, z={self.z:.9g}, w={self.w:.9g})"


def _one(value, name: str) -> np.ndarray:
    """One 3-vector (a batch makes no single Quaternion)."""
    a = as_float_array(value, name)
    if a.shape != (3,):
        raise InvalidInputError(f"{name} must have shape (3,); got {a.shape}", field=name)
    return a


def _other(other) -> Quaternion:
    if not isinstance(other, Quaternion):
        raise InvalidInputError(f"expected a Quaternion; got {type(other).__name__}",
                                field="other")
    return other
