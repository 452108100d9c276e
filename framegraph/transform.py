"""The :class:`Transform` value type: a homogeneous matrix and its kind.

``T_a_b`` maps coordinates expressed in frame ``b`` to coordinates in frame ``a``
(the notes' ``^A_B T``: ``^A N = ^A_B T ^B N``). Transforms compose by
post-multiplication, ``T_a_c = T_a_b @ T_b_c``, so the inner frame names cancel.

Kinds, from the most specific to the most general:

========== ========= ===================================================================
kind       shape     meaning
========== ========= ===================================================================
rigid      4x4       ``[R t; 0 1]`` with ``R`` a rotation (section H)
similarity 4x4       ``[s R t; 0 1]`` with uniform scale ``s > 0``
affine     4x4       last row ``0 0 0 1`` (section K; includes section J's non-uniform
                     scaling, which is *not* a similarity despite the notes' wording,
                     and reflections)
projective 4x4       any invertible 4x4 (section M)
projection 3x4       ``[A | b]`` 3D -> 2D (section M); perspective when ``det A != 0``;
                     it has no inverse
========== ========= ===================================================================

The kind of a product is the most general of its operands; a projection composed with
a spatial transform is a projection.
"""

from __future__ import annotations

import numpy as np

from . import _transform_parts as _parts
from ._kernels import canonical as _canonical
from ._kernels import from_matrix as _from_matrix
from ._kernels import orthonormalize
from ._kinds import _SPATIAL, TransformKind, _parse_kind, _similarity_scale, _verify
from ._kinds import infer_kind as infer_kind
from ._scalar import invert_flat, orth_residual
from ._transform_actions import map_planes, map_points, map_vectors, pixels_and_depth
from ._validation import (
    DEFAULT_ATOL,
    as_batch,
    as_float_array,
    as_tolerance,
    check_class_options,
    readonly,
)
from .errors import InvalidInputError, InvalidTransformError, NotInvertibleError
from .quaternion import Quaternion
from .rotations import euler_from_quat, rotvec_from_quat

__all__ = ["Transform", "TransformKind", "QUATERNION_UNIT_ATOL", "MAX_CONDITION",
           "RIGID_DRIFT_LIMIT"]

QUATERNION_UNIT_ATOL = 1e-3
"""Quaternions given to constructors may be off unit norm by this much (then normalised)."""

MAX_CONDITION = 1e12
"""A general inverse is refused when the condition number exceeds this."""

RIGID_DRIFT_LIMIT = 1e-13
"""A rigid product or inverse whose rotation may be off orthonormal by more than this
(``|R^T R - I|`` in the Frobenius norm, a bound carried through products) is
renormalised to the nearest rotation: rigid results stay orthonormal to rounding."""

_PRODUCT_DRIFT = 4e-15  # what one 3x3 product's rounding can add to |R^T R - I|_F
_RIGID = TransformKind.RIGID
_LAST_ROW = (0.0, 0.0, 0.0, 1.0)


def _renormalize(m: np.ndarray) -> float:
    """Replace the rotation block of the rigid 4x4 ``m`` (writable) by its nearest
    rotation; return the new ``|R^T R - I|_F``."""
    m[:3, :3] = orthonormalize(m[:3, :3])
    return orth_residual(m[:3].ravel().tolist())


@check_class_options
class Transform:
    """An immutable homogeneous transform ``T_a_b`` and its :class:`TransformKind`.

    Parameters
    ----------
    matrix : array_like, shape (4, 4) or (3, 4)
        The homogeneous matrix (copied and stored read-only).
    kind : str or TransformKind, optional
        Declared kind, verified against ``matrix`` within ``atol``; inferred if omitted.
    atol : float
        Tolerance of the inference and verification.

    Examples
    --------
    >>> import numpy as np
    >>> from framegraph import Transform
    >>> T_a_b = Transform.from_rpy([0, 0, 90], translation=[1, 0, 0], degrees=True)
    >>> T_a_b.kind
    <TransformKind.RIGID: 'rigid'>
    >>> T_a_b.apply([1.0, 0.0, 0.0]).round(12)          # a point of b, in a
    array([1., 1., 0.])
    >>> (T_a_b @ T_a_b.inverse()).isclose(Transform.identity())
    True
    """

    __slots__ = ("_matrix", "_kind", "_drift", "__weakref__")
    _matrix: np.ndarray     # declared for type checkers (the slots hold them)
    _kind: TransformKind
    _drift: float | None  # a bound on |R^T R - I| of a rigid rotation (None: not known)
    __array_priority__ = 100  # so ndarray @ Transform defers to us
    __array_ufunc__ = None    # (numpy's matmul ufunc ignores the priority without this)

    def __init__(self, matrix, kind=None, *, atol: float = DEFAULT_ATOL):
        if isinstance(matrix, Transform):
            matrix = matrix._matrix
        m = as_float_array(matrix, "matrix", error=InvalidTransformError)
        if m.shape not in ((4, 4), (3, 4)):
            raise InvalidTransformError(
                f"matrix must have shape (4, 4) (spatial) or (3, 4) (projection); got shape "
                f"{m.shape}", field="matrix", shape=list(m.shape))
        declared = _parse_kind(kind)
        atol = as_tolerance(atol)
        if declared is None:
            declared = infer_kind(m, atol)
        else:
            _verify(m, declared, atol)
        self._matrix = readonly(m)
        self._kind = declared
        self._drift = None

    @classmethod
    def _trusted(cls, matrix: np.ndarray, kind: TransformKind,
                 drift: float | None = None) -> Transform:
        """Wrap an already valid matrix without checks (hot paths only; takes ownership).

        ``drift``: for a rigid matrix, a bound on ``|R^T R - I|_F`` if known (None: it is
        measured when a product or inverse first needs it).
        """
        obj = cls.__new__(cls)
        matrix.setflags(write=False)
        obj._matrix = matrix
        obj._kind = kind
        obj._drift = drift
        return obj

    @classmethod
    def _frozen(cls, matrix: np.ndarray, kind: TransformKind) -> Transform:
        """:meth:`_trusted` of a matrix already read-only (hot paths only)."""
        obj = cls.__new__(cls)
        obj._matrix = matrix
        obj._kind = kind
        obj._drift = None
        return obj

    # constructors -----------------------------------------------------------------------
    @classmethod
    def from_matrix(cls, matrix, kind=None, *, atol: float = DEFAULT_ATOL) -> Transform:
        """Same as ``Transform(matrix, kind)``."""
        return cls(matrix, kind, atol=atol)

    @classmethod
    def identity(cls) -> Transform:
        """The 4x4 identity (rigid)."""
        return cls._trusted(np.eye(4), TransformKind.RIGID, 0.0)

    @classmethod
    def from_rotation_matrix(cls, rotation, translation=None, *, scale: float = 1.0,
                             atol: float = DEFAULT_ATOL, kind=None) -> Transform:
        """``[s R t; 0 1]`` from a 3x3 rotation matrix (validated within ``atol``)."""
        R = _parts.rotation_from_matrix(rotation, atol)
        return cls._trusted(*_parts.spatial_matrix(R, translation, scale, kind))

    @classmethod
    def from_quaternion(cls, quaternion, translation=None, *, scalar_first: bool = False,
                        scale: float = 1.0, unit_atol: float = QUATERNION_UNIT_ATOL,
                        kind=None) -> Transform:
        """From a quaternion (``Quaternion`` or ``[x, y, z, w]``) and a translation.

        A quaternion off unit norm by more than ``unit_atol`` is an error; within it, it
        is normalised.
        """
        R = _parts.rotation_from_quaternion(quaternion, scalar_first, unit_atol)
        return cls._trusted(*_parts.spatial_matrix(R, translation, scale, kind))

    @classmethod
    def from_rpy(cls, rpy, translation=None, *, degrees: bool = False, scale: float = 1.0,
                 kind=None) -> Transform:
        """Roll, pitch, yaw about fixed axes: ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
        R = _parts.rotation_from_rpy(rpy, degrees)
        return cls._trusted(*_parts.spatial_matrix(R, translation, scale, kind))

    @classmethod
    def from_euler(cls, seq: str, angles, translation=None, *, degrees: bool = False,
                   scale: float = 1.0, kind=None) -> Transform:
        """Euler angles, scipy's rule: lowercase extrinsic, uppercase intrinsic."""
        R = _parts.rotation_from_euler(seq, angles, degrees)
        return cls._trusted(*_parts.spatial_matrix(R, translation, scale, kind))

    @classmethod
    def from_axis_angle(cls, axis, angle: float, translation=None, *, degrees: bool = False,
                        scale: float = 1.0, kind=None) -> Transform:
        """A rotation of ``angle`` about ``axis`` (non-zero, normalised here)."""
        R = _parts.rotation_from_axis_angle(axis, angle, degrees)
        return cls._trusted(*_parts.spatial_matrix(R, translation, scale, kind))

    @classmethod
    def from_rotvec(cls, rotvec, translation=None, *, degrees: bool = False,
                    scale: float = 1.0, kind=None) -> Transform:
        """A rotation vector ``theta n``."""
        R = _parts.rotation_from_rotvec(rotvec, degrees)
        return cls._trusted(*_parts.spatial_matrix(R, translation, scale, kind))

    @classmethod
    def from_translation(cls, translation) -> Transform:
        """A pure translation ``[I t; 0 1]`` (section D)."""
        return cls._trusted(*_parts.spatial_matrix(np.eye(3), translation, 1.0))

    @classmethod
    def from_scale(cls, sx: float, sy: float | None = None, sz: float | None = None) -> Transform:
        """Scaling ``diag(sx, sy, sz, 1)`` (section J): a similarity only when uniform."""
        return cls(_parts.scaling_matrix(sx, sy, sz))

    @classmethod
    def from_intrinsics(cls, fx: float, fy: float, cx: float, cy: float,
                        skew: float = 0.0) -> Transform:
        """The pinhole projection ``[K | 0]`` with ``K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]``.

        It maps camera-frame points to homogeneous pixels ``[u, v, s]`` with ``s`` the
        depth along the optical axis (+z).
        """
        m = _parts.pinhole_matrix(fx, fy, cx, cy, skew)
        return cls._trusted(m, TransformKind.PROJECTION)

    # readers ------------------------------------------------------------------------------
    @property
    def matrix(self) -> np.ndarray:
        """The homogeneous matrix, a read-only array (copy it to modify)."""
        return self._matrix

    @property
    def kind(self) -> TransformKind:
        """The :class:`TransformKind`."""
        return self._kind

    @property
    def is_projection(self) -> bool:
        """Whether this is a 3x4 3D -> 2D projection."""
        return self._kind is TransformKind.PROJECTION

    @property
    def is_perspective(self) -> bool:
        """A projection whose ``A`` block is non-singular (section M)."""
        if not self.is_projection:
            return False
        cond = np.linalg.cond(self._matrix[:, :3])  # scale-free, unlike |det A| > eps
        return bool(np.isfinite(cond) and cond < MAX_CONDITION)

    @property
    def translation(self) -> np.ndarray:
        """The translation column ``t`` (rigid, similarity, affine)."""
        self._require(_SPATIAL, "translation")
        return self._matrix[:3, 3].copy()

    @property
    def scale(self) -> float:
        """The uniform scale ``s`` of a rigid (1) or similarity transform."""
        self._require(_SPATIAL[:2], "scale")
        return 1.0 if self._kind is TransformKind.RIGID else _similarity_scale(self._matrix[:3, :3])

    @property
    def rotation(self) -> np.ndarray:
        """The rotation ``R`` of a rigid or similarity transform (scale divided out)."""
        self._require(_SPATIAL[:2], "rotation")
        return self._matrix[:3, :3] / self.scale

    def as_quaternion(self, *, scalar_first: bool = False) -> np.ndarray:
        """The rotation as a unit quaternion, canonical (``w >= 0``)."""
        q = _canonical(_from_matrix(self.rotation))
        return q[[3, 0, 1, 2]] if scalar_first else q

    def quaternion(self) -> Quaternion:
        """The rotation as a :class:`Quaternion` (``w >= 0``)."""
        return Quaternion._trusted(self.as_quaternion())

    def as_rpy(self, *, degrees: bool = False) -> np.ndarray:
        """``[roll, pitch, yaw]`` of the rotation (fixed axes)."""
        return euler_from_quat("xyz", _from_matrix(self.rotation), degrees=degrees)

    def as_euler(self, seq: str, *, degrees: bool = False) -> np.ndarray:
        """Euler angles of the rotation in sequence ``seq``."""
        return euler_from_quat(seq, _from_matrix(self.rotation), degrees=degrees)

    def as_rotvec(self, *, degrees: bool = False) -> np.ndarray:
        """The rotation vector of the rotation."""
        return rotvec_from_quat(_from_matrix(self.rotation), degrees=degrees)

    def _require(self, kinds, what: str) -> None:
        if self._kind not in kinds:
            raise InvalidTransformError(
                f"{what} is defined for {', '.join(k.value for k in kinds)} transforms; this "
                f"one is {self._kind.value}", field=what, kind=self._kind.value)

    # algebra ------------------------------------------------------------------------------
    def __matmul__(self, other):
        if not isinstance(other, Transform):
            return NotImplemented
        if other._kind is TransformKind.PROJECTION:
            raise InvalidTransformError(
                f"cannot compose {self._kind.value} @ projection: a projection maps to a 2D "
                "image and nothing spatial can follow it", field="transform")
        kind = self._kind if self._kind.rank >= other._kind.rank else other._kind
        m = self._matrix @ other._matrix
        if kind is not _RIGID:
            return Transform._trusted(m, kind)
        # rigid @ rigid: each product adds its rounding to |R^T R - I|; renormalise once
        # the bound passes RIGID_DRIFT_LIMIT, so a rigid label stays true however long
        # the chain (the doubling T = T @ R @ T otherwise reaches 0.05 in 50 steps)
        drift = self._rigid_drift() + other._rigid_drift() + _PRODUCT_DRIFT
        if drift > RIGID_DRIFT_LIMIT:
            drift = _renormalize(m)
        return Transform._trusted(m, kind, drift)

    def __rmatmul__(self, other):
        return NotImplemented

    def inverse(self) -> Transform:
        """The inverse transform ``T_b_a`` of ``T_a_b``.

        Closed form for rigid (``[R^T, -R^T t]``, section H; a rotation off orthonormal by
        more than :data:`RIGID_DRIFT_LIMIT` is first replaced by its nearest rotation, so
        the transpose is its inverse) and similarity (``[R^T / s, -R^T t / s]``,
        :func:`framegraph._scalar.invert_flat`); a checked general inverse for affine and projective
        (singular or ill-conditioned -> :class:`NotInvertibleError` with the condition
        number); a 3x4 projection has none.
        """
        m, k = self._matrix, self._kind
        if k is _RIGID:
            drift = self._rigid_drift()
            if drift > RIGID_DRIFT_LIMIT:  # the transpose is the inverse of a rotation only
                m = np.array(m)
                drift = _renormalize(m)
            # |R R^T - I| = |R^T R - I| (same eigenvalues): the drift carries over
            out = np.array(invert_flat(m[:3].ravel().tolist()) + _LAST_ROW).reshape(4, 4)
            return Transform._trusted(out, k, drift)
        if k is TransformKind.SIMILARITY:
            out = np.array(invert_flat(m[:3].ravel().tolist(), similarity=True)
                           + _LAST_ROW).reshape(4, 4)
            return Transform._trusted(out, k)
        if k is TransformKind.PROJECTION:
            raise NotInvertibleError(
                "a 3x4 projection has no inverse (a pixel is a ray, not a point); use "
                "FrameGraph.backproject for rays", kind=k.value)
        block = m[:3, :3] if k is TransformKind.AFFINE else m
        cond = float(np.linalg.cond(block))
        if not np.isfinite(cond) or cond > MAX_CONDITION:
            raise NotInvertibleError(
                f"{k.value} matrix is singular or ill-conditioned (condition number "
                f"{cond:.3g} > {MAX_CONDITION:.0e}); it has no reliable inverse",
                kind=k.value, condition=cond if np.isfinite(cond) else None)
        if k is TransformKind.AFFINE:
            out = np.eye(4)
            Ai = np.linalg.inv(block)
            out[:3, :3] = Ai
            out[:3, 3] = -Ai @ m[:3, 3]
        else:
            out = np.linalg.inv(m)
        return Transform._trusted(out, k)

    def _rigid_drift(self) -> float:
        """``|R^T R - I|_F`` of a rigid transform's rotation, or the bound carried from
        the products that built it (measured once, when unknown)."""
        d = self._drift
        if d is None:
            d = self._drift = orth_residual(self._matrix[:3].ravel().tolist())
        return d

    def _orthonormal(self) -> Transform:
        """``self``, or for a rigid transform whose rotation drifted past
        :data:`RIGID_DRIFT_LIMIT` the same transform with its rotation renormalised (for
        products computed outside ``@``, e.g. a path's matrices multiplied out)."""
        if self._kind is not _RIGID or self._rigid_drift() <= RIGID_DRIFT_LIMIT:
            return self
        m = np.array(self._matrix)
        return Transform._trusted(m, _RIGID, _renormalize(m))

    @property
    def is_invertible(self) -> bool:
        """Whether :meth:`inverse` succeeds."""
        try:
            self.inverse()
        except NotInvertibleError:
            return False
        return True

    # actions ------------------------------------------------------------------------------
    def apply(self, points) -> np.ndarray:
        """Map points of the source frame to the target frame.

        Parameters
        ----------
        points : array_like, shape (N, 3) or (N, 4), or one row (3,) / (4,)
            ``(N, 3)``: real coordinates. ``(N, 4)``: homogeneous ``[x, y, z, h]``, with
            ``h = 0`` for directions (translation then has no effect).

        Returns
        -------
        ndarray
            Same shape as the input for spatial transforms (for a projective 4x4 and
            ``(N, 3)`` input the result is divided by ``h``). For a projection, homogeneous
            pixels ``[u, v, s]`` of shape ``(N, 3)``; see :meth:`project`.
        """
        # the finiteness of (N, 3) points is checked in the same pass as the product
        p, single = as_batch(points, "points", (3, 4), finite=False)
        out = self._apply(p, "points")
        return out[0] if single else out

    def _apply(self, p: np.ndarray, name: str | None = None) -> np.ndarray:
        """``apply`` on a trusted float ``(N, 3|4)`` array; with ``name``, a non-finite
        coordinate of ``p`` is the error that names it."""
        return map_points(self._matrix, self._kind, p, name)

    def apply_vectors(self, vectors) -> np.ndarray:
        """Map direction vectors ``(N, 3)``: the linear part only, no translation.

        Defined for rigid, similarity and affine transforms; for a projective matrix pass
        homogeneous rows with ``h = 0`` to :meth:`apply`.
        """
        self._require(_SPATIAL, "apply_vectors")
        v, single = as_batch(vectors, "vectors", 3)
        out = map_vectors(self._matrix, v)
        return out[0] if single else out

    def apply_planes(self, planes) -> np.ndarray:
        """Map planes ``[nx, ny, nz, d]`` (``n . x + d = 0`` in the source frame).

        Rigid: ``n' = R n``, ``d' = d - n'^T t`` (section I). In general the plane
        transforms by the inverse transpose ``pi' = T^-T pi``. Normals are returned unit
        length (``d`` scaled with them).
        """
        p, single = as_batch(planes, "planes", 4)
        out = map_planes(self._matrix, self._kind, p, lambda: self.inverse()._matrix)
        return out[0] if single else out

    def project(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Pixels ``(u/s, v/s)`` and depth ``s`` of points ``(N, 3)`` (projections only).

        Rows with ``s == 0`` get NaN pixels; callers flag ``s <= 0`` as behind the camera.
        """
        self._require((TransformKind.PROJECTION,), "project")
        p, single = as_batch(points, "points", 3)
        pix, s = pixels_and_depth(self._apply(p))
        return (pix[0], s[0]) if single else (pix, s)

    # comparison / display -----------------------------------------------------------------
    def isclose(self, other: Transform, *, atol: float = DEFAULT_ATOL) -> bool:
        """Element-wise closeness of the matrices (kinds not compared)."""
        if not isinstance(other, Transform):
            raise InvalidInputError("isclose expects a Transform", field="other")
        a, b = self._matrix, other._matrix
        return a.shape == b.shape and bool(np.allclose(a, b, rtol=0, atol=atol))

    def __eq__(self, other) -> bool:
        if not isinstance(other, Transform):
            return NotImplemented
        return self._kind is other._kind and bool(np.array_equal(self._matrix, other._matrix))

    def __hash__(self) -> int:
        return hash((self._kind, self._matrix.tobytes()))

    def __repr__(self) -> str:
        rows = np.array2string(self._matrix, precision=6, suppress_small=True,
                               separator=", ", prefix="Transform(")
        return f"Transform({rows}, kind='{self._kind.value}')"

    def to_dict(self) -> dict:
        """``{"matrix": nested rows, "kind": str}`` (JSON-safe, round-trips exactly)."""
        return {"matrix": self._matrix.tolist(), "kind": self._kind.value}

    @classmethod
    def from_dict(cls, data: dict) -> Transform:
        """Inverse of :meth:`to_dict` (the kind is verified)."""
        if not isinstance(data, dict) or "matrix" not in data:
            raise InvalidTransformError("transform dict needs a 'matrix' field", field="matrix")
        return cls(data["matrix"], data.get("kind"))
