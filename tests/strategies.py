"""Hypothesis strategies and numeric helpers shared by the core-mathematics tests.

Inputs are built independently of the code under test wherever possible: rotation
matrices come from ``scipy.spatial.transform.Rotation`` (an oracle) and transforms are
assembled as raw numpy matrices. Degenerate inputs are steered away from where a
property is undefined (zero quaternions, zero axes, singular or ill-conditioned
matrices); the edge cases themselves are tested explicitly in the test modules.
"""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.spatial.transform import Rotation

from framegraph import Transform

__all__ = [
    "EULER_SEQS",
    "PROPER_SEQS",
    "TAIT_BRYAN_SEQS",
    "affine_matrices",
    "affine_transforms",
    "angles",
    "any_quaternions",
    "assert_angles_close",
    "assert_close",
    "assert_rotation",
    "assert_same_quat",
    "axes",
    "floats",
    "invertible_transforms",
    "plane_with_points",
    "point_batches",
    "points",
    "projective_transforms",
    "rigid_transforms",
    "rotation_matrices",
    "rotvecs",
    "scales",
    "similarity_transforms",
    "spatial_transforms",
    "translations",
    "unit_quaternions",
    "vectors",
    "wrap_angle",
]

_TB = ["xyz", "xzy", "yxz", "yzx", "zxy", "zyx"]
_PROPER = ["xyx", "xzx", "yxy", "yzy", "zxz", "zyz"]
TAIT_BRYAN_SEQS = _TB + [s.upper() for s in _TB]
PROPER_SEQS = _PROPER + [s.upper() for s in _PROPER]
EULER_SEQS = TAIT_BRYAN_SEQS + PROPER_SEQS
"""All 12 axis sequences, extrinsic (lowercase) and intrinsic (uppercase): 24 strings."""


# --------------------------------------------------------------------------- scalars / vectors
def floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Finite floats in ``[lo, hi]`` without subnormals."""
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, allow_subnormal=False)


def vectors(n: int, lo: float = -1.0, hi: float = 1.0) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, (n,), elements=floats(lo, hi))


def angles(lo: float = -np.pi, hi: float = np.pi) -> st.SearchStrategy[float]:
    return floats(lo, hi)


def scales(lo: float = 0.1, hi: float = 10.0) -> st.SearchStrategy[float]:
    return floats(lo, hi)


def translations(bound: float = 10.0) -> st.SearchStrategy[np.ndarray]:
    return vectors(3, -bound, bound)


def points(bound: float = 10.0) -> st.SearchStrategy[np.ndarray]:
    return vectors(3, -bound, bound)


def point_batches(bound: float = 10.0, max_rows: int = 8) -> st.SearchStrategy[np.ndarray]:
    return st.integers(1, max_rows).flatmap(
        lambda n: hnp.arrays(np.float64, (n, 3), elements=floats(-bound, bound)))


def _away_from_zero(v: np.ndarray, fallback, min_norm: float) -> np.ndarray:
    """``v`` if its norm is at least ``min_norm``, otherwise ``v + fallback`` (no filtering)."""
    return v if np.linalg.norm(v) >= min_norm else v + np.asarray(fallback, float)


def axes() -> st.SearchStrategy[np.ndarray]:
    """Unit rotation axes (any direction)."""
    return vectors(3).map(lambda v: _away_from_zero(v, [0.3, -0.5, 0.8], 0.1)).map(
        lambda v: v / np.linalg.norm(v))


# --------------------------------------------------------------------------- rotations
def unit_quaternions() -> st.SearchStrategy[np.ndarray]:
    """Unit quaternions ``[x, y, z, w]``, both signs of ``w``."""
    return vectors(4).map(lambda v: _away_from_zero(v, [0.0, 0.0, 0.0, 1.0], 0.1)).map(
        lambda v: v / np.linalg.norm(v))


def any_quaternions() -> st.SearchStrategy[np.ndarray]:
    """Non-zero quaternions of norm in about ``[0.1, 4]`` (not unit in general)."""
    return vectors(4, -2.0, 2.0).map(lambda v: _away_from_zero(v, [0.0, 0.0, 0.0, 1.0], 0.1))


def rotation_matrices() -> st.SearchStrategy[np.ndarray]:
    """Rotation matrices built by scipy (independent of framegraph)."""
    return unit_quaternions().map(lambda q: Rotation.from_quat(q).as_matrix())


def rotvecs(max_angle: float = np.pi) -> st.SearchStrategy[np.ndarray]:
    """Rotation vectors ``theta n`` with ``theta`` in ``[0, max_angle]``."""
    return st.tuples(axes(), floats(0.0, max_angle)).map(lambda an: an[0] * an[1])


# --------------------------------------------------------------------------- transforms
def _homogeneous(A: np.ndarray, t: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = A
    m[:3, 3] = t
    return m


def rigid_transforms() -> st.SearchStrategy[Transform]:
    return st.builds(lambda R, t: Transform(_homogeneous(R, t), "rigid"),
                     rotation_matrices(), translations())


def similarity_transforms() -> st.SearchStrategy[Transform]:
    """``[s R t; 0 1]`` with ``s`` in ``[0.1, 10]`` away from 1 (so never rigid)."""
    s = st.one_of(floats(0.1, 0.9), floats(1.1, 10.0))
    return st.builds(lambda R, k, t: Transform(_homogeneous(k * R, t), "similarity"),
                     rotation_matrices(), s, translations())


def affine_matrices() -> st.SearchStrategy[np.ndarray]:
    """Well-conditioned 3x3 matrices ``U diag(s) V`` (non-uniform scale, shear, reflection).

    Singular values lie in ``[0.2, 5]`` (condition number <= 25); the determinant has
    either sign.
    """
    sv = hnp.arrays(np.float64, (3,), elements=floats(0.2, 5.0))
    sign = st.sampled_from([1.0, -1.0])
    return st.builds(lambda U, s, V, g: U @ np.diag(s * [1.0, 1.0, g]) @ V,
                     rotation_matrices(), sv, rotation_matrices(), sign)


def affine_transforms() -> st.SearchStrategy[Transform]:
    return st.builds(lambda A, t: Transform(_homogeneous(A, t), "affine"),
                     affine_matrices(), translations())


def _orthogonal4(a: np.ndarray) -> np.ndarray:
    q, _ = np.linalg.qr(a)
    return q


def projective_transforms() -> st.SearchStrategy[Transform]:
    """Invertible 4x4 matrices with a last row far from ``[0, 0, 0, 1]``."""
    o4 = hnp.arrays(np.float64, (4, 4), elements=floats(-1.0, 1.0)).map(_orthogonal4)
    sv = hnp.arrays(np.float64, (4,), elements=floats(0.2, 5.0))
    m = st.builds(lambda U, s, V: U @ np.diag(s) @ V, o4, sv, o4).filter(
        lambda m: np.max(np.abs(m[3] - [0.0, 0.0, 0.0, 1.0])) > 1e-2)
    return m.map(lambda m: Transform(m, "projective"))


def spatial_transforms() -> st.SearchStrategy[Transform]:
    """Rigid, similarity or affine (the kinds with a translation and a plane action)."""
    return st.one_of(rigid_transforms(), similarity_transforms(), affine_transforms())


def invertible_transforms() -> st.SearchStrategy[Transform]:
    """Every invertible kind: rigid, similarity, affine, projective."""
    return st.one_of(spatial_transforms(), projective_transforms())


# --------------------------------------------------------------------------- planes
def plane_with_points(max_rows: int = 6) -> st.SearchStrategy[tuple[np.ndarray, np.ndarray]]:
    """A plane ``[n, d]`` (non-zero, not unit, normal) and points ``x`` with ``n.x + d = 0``."""

    def build(n, d, w):
        n = _away_from_zero(n, [0.2, 0.9, -0.4], 0.1) * 3.0
        x = w - ((w @ n + d) / (n @ n))[:, None] * n
        return np.concatenate([n, [d]]), x

    pts = st.integers(1, max_rows).flatmap(
        lambda k: hnp.arrays(np.float64, (k, 3), elements=floats(-10.0, 10.0)))
    return st.builds(build, vectors(3), floats(-10.0, 10.0), pts)


# --------------------------------------------------------------------------- helpers
def assert_close(actual, desired, *, atol: float = 0.0, rtol: float = 0.0) -> None:
    """``numpy.testing.assert_allclose`` with an explicit tolerance: both default to 0.

    (numpy's default ``rtol=1e-7`` would silently dominate a small ``atol``.)
    """
    np.testing.assert_allclose(actual, desired, rtol=rtol, atol=atol)


def assert_rotation(R, atol: float = 1e-9) -> None:
    """``R^-1 = R^T`` (orthonormal columns) and ``det R = +1``, for one matrix or a batch."""
    R = np.asarray(R, dtype=float)
    assert R.shape[-2:] == (3, 3), R.shape
    assert np.isfinite(R).all()
    eye = np.broadcast_to(np.eye(3), R.shape)
    Rt = np.swapaxes(R, -1, -2)
    assert_close(Rt @ R, eye, atol=atol)
    assert_close(np.linalg.inv(R), Rt, atol=atol)
    assert_close(np.linalg.det(R), 1.0, atol=atol)


def assert_same_quat(p, q, atol: float = 1e-9) -> None:
    """``p`` equals ``q`` or ``-q`` (the double cover), component-wise within ``atol``."""
    p, q = np.asarray(p, float), np.asarray(q, float)
    ok = np.allclose(p, q, atol=atol, rtol=0) or np.allclose(p, -q, atol=atol, rtol=0)
    assert ok, f"{p} is neither {q} nor its negative"


def wrap_angle(a):
    """Angles mapped to ``[-pi, pi)``."""
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


def assert_angles_close(a, b, atol: float = 1e-9) -> None:
    """Angles equal modulo ``2 pi``."""
    d = wrap_angle(np.asarray(a, float) - np.asarray(b, float))
    assert np.all(np.abs(d) <= atol), f"angles {a} and {b} differ by {d}"
