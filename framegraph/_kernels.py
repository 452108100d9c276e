"""The batch numpy kernels: one home for each formula on arrays of quaternions and matrices.

Every function here trusts its arguments (float64 arrays of the right trailing shape,
checked by the public functions of :mod:`framegraph.quaternion`,
:mod:`framegraph.rotations` and :mod:`framegraph.transform` on the way in). Quaternions
are scalar last, ``[..., x, y, z, w]``. The scalar float forms of the same formulas,
for one value at a time on the hot paths, are in :mod:`framegraph._scalar`.

Large batches are processed in blocks of :data:`BLOCK` rows so that the temporaries
of a kernel stay in cache.
"""

from __future__ import annotations

import numpy as np

from . import _scalar
from .errors import InvalidInputError

try:  # optional C build of apply_affine's loop (framegraph/_ckernels.c)
    from ._ckernels import apply_affine as _c_apply_affine
except ImportError:  # pragma: no cover - built without a C compiler
    _c_apply_affine = None

BLOCK = 8192  # rows per block: the temporaries of a kernel stay in cache


def blocks(n: int):
    """Slices of ``range(n)`` of at most :data:`BLOCK` rows."""
    for start in range(0, n, BLOCK):
        yield slice(start, min(start + BLOCK, n))


# --------------------------------------------------------------------------- products
def multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p q`` (broadcast), in cache-sized blocks."""
    shape = np.broadcast_shapes(p.shape, q.shape)
    if len(shape) == 2 and shape[0] > BLOCK:
        p, q = np.broadcast_to(p, shape), np.broadcast_to(q, shape)
        out = np.empty(shape)
        for b in blocks(shape[0]):
            _multiply_into(p[b], q[b], out[b])
        return out
    out = np.empty(shape)
    _multiply_into(p, q, out)
    return out


def _multiply_into(p: np.ndarray, q: np.ndarray, out: np.ndarray) -> None:
    px, py, pz, pw = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qx, qy, qz, qw = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # v3 = w1 v2 + w2 v1 + v1 x v2 ;  w3 = w1 w2 - v1 . v2
    out[..., 0] = pw * qx + qw * px + (py * qz - pz * qy)
    out[..., 1] = pw * qy + qw * py + (pz * qx - px * qz)
    out[..., 2] = pw * qz + qw * pz + (px * qy - py * qx)
    out[..., 3] = pw * qw - (px * qx + py * qy + pz * qz)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` by unit quaternions ``q``: ``q v q^-1``.

    Uses the expansion ``v' = v + 2 w (u x v) + 2 u x (u x v)`` with ``u`` the vector
    part, two cross products instead of two quaternion products.
    """
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def apply_affine(m: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, bool | None]:
    """``(p @ A.T + t, finite)`` for points ``p (N, 3)`` and ``m``'s top rows ``[A | t]``
    (a 4x4 or a 3x4 matrix).

    One pass over memory in C (``framegraph._ckernels``: each point read once, each
    result written once, at the speed of a copy) when it was built, which also says
    whether every coordinate of ``p`` was finite (``finite``); otherwise
    :func:`apply_affine_numpy`, with ``finite`` None (not checked). The result is a new
    ``(N, 3)`` array.
    """
    if _c_apply_affine is None:
        return apply_affine_numpy(m, p), None
    out = np.empty(p.shape)
    finite = _c_apply_affine(np.ascontiguousarray(m[:3]), np.ascontiguousarray(p), out)
    return out, finite


def apply_affine_numpy(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    """:func:`apply_affine` in numpy: ``A p^T`` as one BLAS product, ``+= t`` on its
    contiguous rows, the transpose returned (two passes over memory)."""
    out = m[:3, :3] @ p.T
    out += m[:3, 3:4]
    return out.T


# --------------------------------------------------------------------------- quaternion -> matrix
def to_matrix(q: np.ndarray, norm2: np.ndarray | None = None) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of quaternions of any non-zero norm.

    ``R = I - 2/|q|^2 [...]``: ``s = 2 / |q|^2``, entries ``1 - (yy + zz)``,
    ``xy - wz``... with ``xx = x * (x s)``. ``norm2``, if given (shape
    ``q.shape[:-1]``), receives ``|q|^2``, computed anyway.
    """
    out = np.empty(q.shape[:-1] + (3, 3))
    if norm2 is None:
        norm2 = np.empty(q.shape[:-1])
    if q.ndim == 2 and len(q) > 64:
        # per block: x, y, z, w as contiguous rows, the 9 entries as contiguous rows of
        # a buffer, one transposing copy into the output (no strided arithmetic)
        flat = out.reshape(-1, 9)
        buf = np.empty((9, min(len(q), BLOCK)))
        for b in blocks(len(q)):
            rows = buf[:, : b.stop - b.start]
            _matrix_entries(q[b].T.copy(), rows, norm2[b])
            flat[b] = rows.T
    else:
        x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        _matrix_entries((x, y, z, w), [out[..., i, j] for i in range(3) for j in range(3)],
                        norm2)
    return out


def _matrix_entries(c, r, norm2: np.ndarray) -> None:
    """``r[k]`` = entry k (row-major) of the matrices of quaternions ``c = (x, y, z, w)``
    (arrays of one shape; ``r`` writable arrays of that shape, e.g. strided views)."""
    x, y, z, w = c
    np.multiply(x, x, out=norm2)
    norm2 += y * y
    norm2 += z * z
    norm2 += w * w
    s = 2.0 / norm2
    xs, ys, zs = x * s, y * s, z * s
    wx, wy, wz = w * xs, w * ys, w * zs
    xx, xy, xz = x * xs, x * ys, x * zs
    yy, yz, zz = y * ys, y * zs, z * zs
    np.add(yy, zz, out=r[0])
    np.subtract(1.0, r[0], out=r[0])
    np.subtract(xy, wz, out=r[1])
    np.add(xz, wy, out=r[2])
    np.add(xy, wz, out=r[3])
    np.add(xx, zz, out=r[4])
    np.subtract(1.0, r[4], out=r[4])
    np.subtract(yz, wx, out=r[5])
    np.subtract(xz, wy, out=r[6])
    np.add(yz, wx, out=r[7])
    np.add(xx, yy, out=r[8])
    np.subtract(1.0, r[8], out=r[8])


def to_matrix_symmetric(q: np.ndarray) -> np.ndarray:
    """The notes' second (symmetric-diagonal) form, for unit quaternions: the diagonal
    ``x^2 + w^2 - y^2 - z^2``... instead of ``1 - 2 (y^2 + z^2)``."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = to_matrix(q)
    out[..., 0, 0] = x * x + w * w - y * y - z * z
    out[..., 1, 1] = -x * x + y * y + w * w - z * z
    out[..., 2, 2] = -y * y - x * x + z * z + w * w
    return out


# --------------------------------------------------------------------------- matrix -> quaternion
def from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternions of rotation matrices ``(..., 3, 3)``, Shepperd's method.

    Divides by the largest of ``w, x, y, z`` (picked per matrix), so it is exact at 0
    and pi. All four candidates are formed and one is selected per row, in blocks. One
    matrix takes the scalar form (:func:`framegraph._scalar.quat_from_rows`).
    """
    R = np.asarray(R)
    if R.shape == (3, 3):  # one matrix: scalar math beats a dozen tiny array operations
        return np.array(_scalar.quat_from_rows(R.tolist()))
    flat = R.reshape(-1, 9)
    q = np.empty((flat.shape[0], 4))
    for b in blocks(flat.shape[0]):
        _from_matrix_into(flat[b], q[b])
    return q.reshape(R.shape[:-2] + (4,))


def _from_matrix_into(r: np.ndarray, out: np.ndarray) -> None:
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (r[:, i] for i in range(9))
    tr = r00 + r11 + r22
    choice = np.argmax(np.stack([r00, r11, r22, tr], axis=1), axis=1)
    cx, cy, cz = choice == 0, choice == 1, choice == 2
    s01, s02, s12 = r01 + r10, r02 + r20, r12 + r21
    d21, d02, d10 = r21 - r12, r02 - r20, r10 - r01
    # candidates, by the component that is largest: w (default), x, y, z
    out[:, 0] = np.where(cx, 1.0 + r00 - r11 - r22, np.where(cy, s01, np.where(cz, s02, d21)))
    out[:, 1] = np.where(cx, s01, np.where(cy, 1.0 - r00 + r11 - r22, np.where(cz, s12, d02)))
    out[:, 2] = np.where(cx, s02, np.where(cy, s12, np.where(cz, 1.0 - r00 - r11 + r22, d10)))
    out[:, 3] = np.where(cx, d21, np.where(cy, d02, np.where(cz, d10, 1.0 + tr)))
    out /= np.sqrt(np.einsum("ij,ij->i", out, out))[:, None]


# --------------------------------------------------------------------------- sign, axis-angle
def canonical(q: np.ndarray) -> np.ndarray:
    """Flip sign so that w > 0, or (w == 0) the first non-zero of x, y, z is > 0."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    neg = (w < 0) | ((w == 0) & ((x < 0) | ((x == 0) & ((y < 0) | ((y == 0) & (z < 0))))))
    return np.where(neg[..., None], -q, q)


def axis_angle(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit axis and angle in [0, pi] of unit quaternions; axis (1, 0, 0) at angle 0."""
    q = canonical(q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 3])
    safe = s > 0
    axis = np.where(safe[..., None], v / np.where(safe, s, 1.0)[..., None],
                    np.array([1.0, 0.0, 0.0]))
    return axis, angle


def from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """``[sin(theta/2) n, cos(theta/2)]`` of unit axes and angles (broadcast)."""
    half = 0.5 * angle
    out = np.empty(np.broadcast_shapes(axis.shape[:-1], np.shape(angle)) + (4,))
    out[..., :3] = np.sin(half)[..., None] * axis
    out[..., 3] = np.cos(half)
    return out


def from_rotvec(v: np.ndarray) -> np.ndarray:
    """Unit quaternions of rotation vectors ``theta n`` (the zero vector is identity)."""
    with np.errstate(over="ignore"):
        theta = np.linalg.norm(v, axis=-1)
    if not np.isfinite(theta).all():
        raise InvalidInputError("rotvec is too large: its norm (the angle) overflows float64",
                                field="rotvec")
    # sin(theta/2)/theta, with its Taylor series near 0 (no division by zero)
    small = theta < 1e-4
    t2 = theta * theta
    k = np.where(small, 0.5 - t2 / 48.0 + t2 * t2 / 3840.0,
                 np.sin(0.5 * theta) / np.where(small, 1.0, theta))
    out = np.empty(v.shape[:-1] + (4,))
    out[..., :3] = k[..., None] * v
    out[..., 3] = np.cos(0.5 * theta)
    return out


# --------------------------------------------------------------------------- slerp
def slerp(a: np.ndarray, b: np.ndarray, t, shortest: bool = True) -> np.ndarray:
    """Slerp of unit quaternions at ``t`` (broadcast); below ``sin(omega) < 1e-9`` the
    weights are linear. ``shortest=False`` between ``q`` and ``-q`` is refused."""
    dot = np.einsum("...i,...i->...", a, b)
    if shortest:
        b = np.where((dot < 0)[..., None], -b, b)
        dot = np.abs(dot)
    elif np.any((dot < -1.0 + 1e-12) & (np.asarray(t) > 0) & (np.asarray(t) < 1)):
        raise InvalidInputError(
            "slerp with shortest=False between opposite quaternions q and -q is undefined "
            "(every great circle through them is as short); use shortest=True", field="q1")
    dot = np.clip(dot, -1.0, 1.0)
    omega = np.arccos(dot)
    so = np.sin(omega)
    small = so < 1e-9
    so_safe = np.where(small, 1.0, so)
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * omega) / so_safe)
    w1 = np.where(small, t, np.sin(t * omega) / so_safe)
    out = w0[..., None] * a + w1[..., None] * b
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


# --------------------------------------------------------------------------- rotation matrices
def elementary(axis: int, angle) -> np.ndarray:
    """Rotation matrices about coordinate axis ``axis`` (0, 1, 2) by ``angle``."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(np.shape(angle) + (3, 3))
    i, j = (axis + 1) % 3, (axis + 2) % 3
    out[..., axis, axis] = 1.0
    out[..., i, i], out[..., i, j] = c, -s
    out[..., j, i], out[..., j, j] = s, c
    return out


def euler_matrix(axes, extrinsic: bool, ang: np.ndarray) -> np.ndarray:
    """Rotation matrices of Euler angles ``ang (..., 3)`` about ``axes`` (three of 0, 1,
    2): ``m2 m1 m0`` extrinsic, ``m0 m1 m2`` intrinsic."""
    m = [elementary(ax, ang[..., i]) for i, ax in enumerate(axes)]
    return m[2] @ m[1] @ m[0] if extrinsic else m[0] @ m[1] @ m[2]


def orth_det(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``max |R^T R - I|`` and ``det R`` per matrix, in closed form and in blocks.

    (A batched ``R^T @ R`` and ``np.linalg.det`` cost one tiny BLAS call and one LU
    factorisation per matrix; this is a few vector operations per block.)
    """
    flat = R.reshape(-1, 9)
    n = flat.shape[0]
    orth, det = np.empty(n), np.empty(n)
    for b in blocks(n):
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = (flat[b, i] for i in range(9))
        res = np.abs(np.stack([
            r00 * r00 + r10 * r10 + r20 * r20 - 1.0,
            r01 * r01 + r11 * r11 + r21 * r21 - 1.0,
            r02 * r02 + r12 * r12 + r22 * r22 - 1.0,
            r00 * r01 + r10 * r11 + r20 * r21,
            r00 * r02 + r10 * r12 + r20 * r22,
            r01 * r02 + r11 * r12 + r21 * r22]))
        orth[b] = res.max(axis=0)
        det[b] = (r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20)
                  + r02 * (r10 * r21 - r11 * r20))
    shape = R.shape[:-2]
    return orth.reshape(shape), det.reshape(shape)


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """The rotation nearest to a nearly orthonormal ``R`` (3x3): its polar factor.

    Newton-Schulz (Bjorck) steps ``R <- R (3 I - R^T R) / 2``, which square the
    residual ``|R^T R - I|`` each time (``1e-7 -> 1e-14 -> rounding``); far from
    orthonormal (residual above 0.1, where the steps may not converge) the SVD
    projection ``U V^T`` instead.
    """
    eye = np.eye(3)
    for _ in range(6):
        E = R.T @ R - eye
        res = float(np.abs(E).max())
        if res <= 1e-15:
            break
        if res > 0.1:
            U, _, Vt = np.linalg.svd(R)
            return U @ Vt
        R = R - 0.5 * (R @ E)
    return R


# --------------------------------------------------------------------------- Euler extraction
def euler_from_quat(axes, extrinsic: bool, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Euler angles ``(N, 3)`` of unit quaternions ``a (N, 4)`` and the gimbal-lock mask.

    Bernardes & Viollet (2022), directly on the quaternion. The first and third angles
    lie in ``[-pi, pi]``; the second in ``[0, pi]`` for proper sequences and
    ``[-pi/2, pi/2]`` for Tait-Bryan ones. At gimbal lock (second angle within
    ``_scalar.GIMBAL_EPS`` of 0 or pi, before the shift) the third angle is 0 and the
    first takes the whole rotation. The scalar form for ``xyz`` is
    :func:`framegraph._scalar.rpy_from_quat`.
    """
    if not extrinsic:
        axes = axes[::-1]
    i, j, k = axes
    proper = i == k
    if proper:
        k = 3 - i - j
    sign = (i - j) * (j - k) * (k - i) // 2
    w = a[:, 3]
    if proper:
        qa, qb, qc, qd = w, a[:, i], a[:, j], a[:, k] * sign
    else:
        qa, qb = w - a[:, j], a[:, i] + a[:, k] * sign
        qc, qd = a[:, j] + w, a[:, k] * sign - a[:, i]
    out = np.empty((a.shape[0], 3))
    out[:, 1] = 2.0 * np.arctan2(np.hypot(qc, qd), np.hypot(qa, qb))
    eps = _scalar.GIMBAL_EPS
    lock0 = np.abs(out[:, 1]) <= eps
    lockpi = np.abs(out[:, 1] - np.pi) <= eps
    locked = lock0 | lockpi
    half_sum = np.arctan2(qb, qa)
    half_diff = np.arctan2(qd, qc)
    first = half_sum - half_diff
    third = half_sum + half_diff
    # at a singularity only the sum (or difference) is defined: put it all in one angle
    lock_val = np.where(lock0, 2.0 * half_sum, 2.0 * half_diff * (-1.0 if extrinsic else 1.0))
    zero_idx, val_idx = (2, 0) if extrinsic else (0, 2)
    res = [first, None, third]
    res[zero_idx] = np.where(locked, 0.0, res[zero_idx])
    res[val_idx] = np.where(locked, lock_val, res[val_idx])
    out[:, 0], out[:, 2] = res[0], res[2]
    if not proper:
        out[:, 2] *= sign
        out[:, 1] -= np.pi / 2
    if not extrinsic:
        out = out[:, ::-1].copy()
    out = (out + np.pi) % (2 * np.pi) - np.pi
    # the second angle of a proper sequence lives in [0, pi]; keep pi as pi
    if proper:
        out[:, 1] = np.where(lockpi, np.pi, np.abs(out[:, 1]))
    return out, locked
