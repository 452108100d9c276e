"""The scalar float forms of the formulas the hot paths use: one home for each.

The batch numpy kernels live in :mod:`framegraph._kernels`; these are the same formulas
on Python floats, for one value at a time, where a dozen tiny numpy calls would cost
more than the arithmetic (one edge, one lookup answer, one interpolation).

Each function's operation order is part of its contract: the C evaluator
(``framegraph/_speedups.c``) repeats some of them and is checked against them bit for
bit, so an edit that regroups a sum here changes results there. The functions that
the C code mirrors say so.

Layouts
-------
* quaternion: ``x, y, z, w`` floats (scalar last), unit unless said otherwise.
* ``rows``: a 3x3 rotation as nested sequences ``((r00, r01, r02), (r10, ...), ...)``.
* ``flat9`` / ``flat12``: the top 3x3 / 3x4 of a matrix as a tuple of floats, row-major
  (``flat12 = (r00, r01, r02, tx, r10, r11, r12, ty, r20, r21, r22, tz)``).
* ``qts``: ``(x, y, z, w, tx, ty, tz, s)``, the transform ``[s R(q) | t]``.

This module imports only :mod:`math` (and numpy for ``arctan2``, see
:func:`rpy_from_quat`); it is below every other module of the package.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "NLERP_ABOVE", "quat_from_rows", "quat_from_flat", "canonical", "quat_to_flat9",
    "qts_to_flat12", "invert_flat", "compose_flat", "slerp", "slerp_constants",
    "slerp_at", "interpolate_qts_flat", "invert_qts", "compose_qts", "rpy_from_quat",
    "rpy_from_flat", "orth_residual", "orth_max_det",
]

_sin, _acos, _sqrt, _cbrt = math.sin, math.acos, math.sqrt, math.cbrt

NLERP_ABOVE = 0.9999999
"""Above this ``|q0 . q1|`` slerp is a normalised lerp (weights ``1 - u, u``): the arc is
so short that ``sin(omega)`` would lose the precision the weights need."""


# --------------------------------------------------------------------------- quaternion <-> 3x3
def quat_from_rows(rows, s: float = 1.0) -> tuple[float, float, float, float]:
    """Unit quaternion (``w >= 0``) of a 3x3 rotation given as rows (divided by ``s``).

    Shepperd's method: divides by the largest of ``4w, 4x, 4y, 4z`` (chosen by the
    trace and the diagonal), so it is exact at 0 and pi; then normalised, with the
    sign making ``w >= 0``.

    Examples
    --------
    >>> quat_from_rows(((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)))
    (0.0, 0.0, 0.7071067811865475, 0.7071067811865476)
    """
    (a, b, c), (d, e, f), (g, h, i) = rows
    if s != 1.0:
        a, b, c, d, e, f, g, h, i = (v / s for v in (a, b, c, d, e, f, g, h, i))
    tr = a + e + i
    if tr >= a and tr >= e and tr >= i:
        w4 = 2.0 * _sqrt(1.0 + tr)
        q = ((h - f) / w4, (c - g) / w4, (d - b) / w4, 0.25 * w4)
    elif a >= e and a >= i:
        x4 = 2.0 * _sqrt(1.0 + a - e - i)
        q = (0.25 * x4, (b + d) / x4, (c + g) / x4, (h - f) / x4)
    elif e >= i:
        y4 = 2.0 * _sqrt(1.0 - a + e - i)
        q = ((b + d) / y4, 0.25 * y4, (f + h) / y4, (c - g) / y4)
    else:
        z4 = 2.0 * _sqrt(1.0 - a - e + i)
        q = ((c + g) / z4, (f + h) / z4, 0.25 * z4, (d - b) / z4)
    n = _sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[3] < 0:
        n = -n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def quat_from_flat(f, s: float = 1.0) -> tuple[float, float, float, float]:
    """:func:`quat_from_rows` of a ``flat9`` or ``flat12`` rotation block."""
    if len(f) == 12:
        return quat_from_rows((f[0:3], f[4:7], f[8:11]), s)
    return quat_from_rows((f[0:3], f[3:6], f[6:9]), s)


def canonical(x: float, y: float, z: float, w: float) -> tuple[float, float, float, float]:
    """The sign of ``q`` with ``w > 0``, or at ``w == 0`` the first non-zero of ``x, y, z``
    positive (the batch kernel ``_kernels.canonical``'s rule)."""
    if w < 0.0 or (w == 0.0 and (x < 0.0 or (x == 0.0 and (y < 0.0 or (y == 0.0 and z < 0.0))))):
        return -x, -y, -z, -w
    return x, y, z, w


def quat_to_flat9(x: float, y: float, z: float, w: float) -> tuple[float, ...]:
    """``R(q)`` of a unit quaternion as 9 floats, row-major (the entries of
    :func:`qts_to_flat12` with ``s = 1``, bit for bit: ``1.0 * v`` is ``v``)."""
    f = qts_to_flat12(x, y, z, w, 0.0, 0.0, 0.0, 1.0)
    return f[0:3] + f[4:7] + f[8:11]


def qts_to_flat12(x: float, y: float, z: float, w: float, tx: float, ty: float, tz: float,
                  s: float) -> tuple[float, ...]:
    """``[s R(q) | t]`` as 12 floats, row-major, for a unit quaternion.

    Operation order (kept by ``history._interpolate_rigid_flat``, ``_plan.evaluate_quat``
    and the C evaluator): ``xx, yy, zz, xy, xz, yz, wx, wy, wz`` as products, then
    ``s * (1 - 2 * (yy + zz))`` on the diagonal and ``s * 2 * (xy - wz)`` (that is
    ``(s * 2) * (xy - wz)``) off it.

    Examples
    --------
    >>> qts_to_flat12(0.0, 0.0, 0.0, 1.0, 1.0, 2.0, 3.0, 1.0)
    (1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 2.0, 0.0, 0.0, 1.0, 3.0)
    """
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return (s * (1 - 2 * (yy + zz)), s * 2 * (xy - wz), s * 2 * (xz + wy), tx,
            s * 2 * (xy + wz), s * (1 - 2 * (xx + zz)), s * 2 * (yz - wx), ty,
            s * 2 * (xz - wy), s * 2 * (yz + wx), s * (1 - 2 * (xx + yy)), tz)


# --------------------------------------------------------------------------- flat 3x4 algebra
def invert_flat(f, similarity: bool = False) -> tuple[float, ...]:
    """Closed-form inverse of a rigid (or, with ``similarity=True``, similarity) ``flat12``.

    Rigid: ``[R^T | -R^T t]``. Similarity ``A = s R``: ``A^-1 = A^T / s^2`` with
    ``s = cbrt(det A)``: the nine entries are first multiplied by
    ``c = 1.0 / cbrt(det) ** 2``, then transposed as in the rigid case. Operation order
    is ``_plan.invert_flat``'s: ``-(r0 * tx + r3 * ty + r6 * tz)`` for the first
    translation, ``det`` expanded along the first row.

    Examples
    --------
    >>> invert_flat((0.0, -1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0))
    (0.0, 1.0, 0.0, -0.0, -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, -0.0)
    """
    r0, r1, r2, tx, r3, r4, r5, ty, r6, r7, r8, tz = f
    if similarity:
        det = (r0 * (r4 * r8 - r5 * r7) - r1 * (r3 * r8 - r5 * r6)
               + r2 * (r3 * r7 - r4 * r6))
        c = 1.0 / _cbrt(det) ** 2
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = (r0 * c, r1 * c, r2 * c, r3 * c, r4 * c,
                                              r5 * c, r6 * c, r7 * c, r8 * c)
    return (r0, r3, r6, -(r0 * tx + r3 * ty + r6 * tz),
            r1, r4, r7, -(r1 * tx + r4 * ty + r7 * tz),
            r2, r5, r8, -(r2 * tx + r5 * ty + r8 * tz))


def compose_flat(a, b) -> tuple[float, ...]:
    """``a @ b`` of two ``flat12`` (affine 3x4 with the implied last row ``0 0 0 1``, or
    a 3x4 projection ``a``): ``_plan.evaluate_flat``'s expressions, left to right
    (``a0 * b0 + a1 * b4 + a2 * b8``, then ``+ a3`` on the translation)."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8, b9, b10, b11 = b
    return (a0 * b0 + a1 * b4 + a2 * b8, a0 * b1 + a1 * b5 + a2 * b9,
            a0 * b2 + a1 * b6 + a2 * b10, a0 * b3 + a1 * b7 + a2 * b11 + a3,
            a4 * b0 + a5 * b4 + a6 * b8, a4 * b1 + a5 * b5 + a6 * b9,
            a4 * b2 + a5 * b6 + a6 * b10, a4 * b3 + a5 * b7 + a6 * b11 + a7,
            a8 * b0 + a9 * b4 + a10 * b8, a8 * b1 + a9 * b5 + a10 * b9,
            a8 * b2 + a9 * b6 + a10 * b10, a8 * b3 + a9 * b7 + a10 * b11 + a11)


def orth_max_det(f) -> tuple[float, float]:
    """``(max |R^T R - I|, det R)`` of a ``flat9`` block: the largest entry of the Gram
    residual (as the batch kernel ``_kernels.orth_det``) and the determinant expanded
    along the first row."""
    a, b, c, d, e, g, h, i, j = f
    res = max(abs(a * a + d * d + h * h - 1.0), abs(b * b + e * e + i * i - 1.0),
              abs(c * c + g * g + j * j - 1.0), abs(a * b + d * e + h * i),
              abs(a * c + d * g + h * j), abs(b * c + e * g + i * j))
    det = a * (e * j - g * i) - b * (d * j - g * h) + c * (d * i - e * h)
    return res, det


def orth_residual(f) -> float:
    """``|R^T R - I|`` in the Frobenius norm (>= the largest entry) of a ``flat9`` or
    ``flat12`` rotation block: the drift measure of :class:`~framegraph.Transform`."""
    if len(f) == 12:
        a, b, c, _, d, e, g, _, h, i, j, _ = f
    else:
        a, b, c, d, e, g, h, i, j = f
    c00 = a * a + d * d + h * h - 1.0
    c11 = b * b + e * e + i * i - 1.0
    c22 = c * c + g * g + j * j - 1.0
    c01 = a * b + d * e + h * i
    c02 = a * c + d * g + h * j
    c12 = b * c + e * g + i * j
    return _sqrt(c00 * c00 + c11 * c11 + c22 * c22
                 + 2.0 * (c01 * c01 + c02 * c02 + c12 * c12))


# --------------------------------------------------------------------------- slerp
def slerp(a, b, u: float) -> tuple[float, float, float, float]:
    """Shortest-arc slerp of unit quaternions ``a`` and ``b`` (4-sequences) at ``u``.

    The form of ``history._interpolate_rigid_flat``: ``dot``; ``b`` negated when
    ``dot < 0``; weights ``1 - u, u`` above :data:`NLERP_ABOVE`, else
    ``omega = acos(min(dot, 1.0))``, ``sin((1 - u) omega) / sin(omega)`` and
    ``sin(u omega) / sin(omega)`` (divisions); the sum then divided by its norm.
    """
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    dot = ax * bx + ay * by + az * bz + aw * bw
    if dot < 0.0:  # q and -q are one rotation: take the short way round
        bx, by, bz, bw, dot = -bx, -by, -bz, -bw, -dot
    if dot > NLERP_ABOVE:
        wa, wb = 1.0 - u, u
    else:
        omega = _acos(min(dot, 1.0))
        so = _sin(omega)
        wa, wb = _sin((1.0 - u) * omega) / so, _sin(u * omega) / so
    x, y, z, w = wa * ax + wb * bx, wa * ay + wb * by, wa * az + wb * bz, wa * aw + wb * bw
    n = _sqrt(x * x + y * y + z * z + w * w)
    return x / n, y / n, z / n, w / n


def interpolate_qts_flat(pa, pb, u: float) -> tuple[float, ...]:
    """The ``flat12`` between two ``(q, t, s)`` parts at fraction ``u``: :func:`slerp`
    of the rotations, ``ta + u * (tb - ta)`` and ``sa + u * (sb - sa)`` (that order),
    then :func:`qts_to_flat12` (``history._interpolate_rigid_flat``, bit for bit)."""
    qa, ta, sa = pa
    qb, tb, sb = pb
    x, y, z, w = slerp(qa, qb, u)
    return qts_to_flat12(x, y, z, w, ta[0] + u * (tb[0] - ta[0]), ta[1] + u * (tb[1] - ta[1]),
                         ta[2] + u * (tb[2] - ta[2]), sa + u * (sb - sa))


def slerp_constants(a, b):
    """The per-interval constants of :func:`slerp_at`: ``(bx, by, bz, bw, omega,
    inv_so)``, ``b`` sign-flipped to the short arc, ``omega = inv_so = None`` above
    :data:`NLERP_ABOVE`, else ``acos(min(dot, 1.0))`` and ``1.0 / sin(omega)``
    (``history._interval``; the C evaluator reads these from the sample)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    dot = ax * bx + ay * by + az * bz + aw * bw
    if dot < 0.0:  # q and -q are one rotation: take the short way round
        bx, by, bz, bw, dot = -bx, -by, -bz, -bw, -dot
    if dot > NLERP_ABOVE:
        return bx, by, bz, bw, None, None
    omega = _acos(min(dot, 1.0))
    return bx, by, bz, bw, omega, 1.0 / _sin(omega)


def slerp_at(ax, ay, az, aw, bx, by, bz, bw, omega, inv_so, u: float):
    """The unit quaternion at ``u`` from :func:`slerp_constants`: weights ``1 - u, u``
    when ``omega`` is None, else ``sin((1 - u) * omega) * inv_so`` and
    ``sin(u * omega) * inv_so`` (products, unlike :func:`slerp`); normalised by
    multiplying with ``n = 1.0 / sqrt(x*x + y*y + z*z + w*w)`` (``history.at_qts``;
    mirrored by the C evaluator)."""
    if omega is None:
        wa, wb = 1.0 - u, u
    else:
        wa, wb = _sin((1.0 - u) * omega) * inv_so, _sin(u * omega) * inv_so
    x, y, z, w = wa * ax + wb * bx, wa * ay + wb * by, wa * az + wb * bz, wa * aw + wb * bw
    n = 1.0 / _sqrt(x * x + y * y + z * z + w * w)
    return x * n, y * n, z * n, w * n


# --------------------------------------------------------------------------- qts algebra
def invert_qts(x, y, z, w, vx, vy, vz, s):
    """The inverse of ``[s R(q) | v]`` as qts: ``q*``, ``-R(q*) v / s``, ``1 / s``.

    ``_plan.evaluate_quat``'s inverted step (mirrored by the C evaluator):
    ``c = q_v x v``, ``s = 1.0 / s``, ``vx = -s * (vx - 2.0 * (w * cx - y * cz + z * cy))``
    (and the cyclic others), then ``x, y, z = -x, -y, -z``.
    """
    cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
    s = 1.0 / s
    vx = -s * (vx - 2.0 * (w * cx - y * cz + z * cy))
    vy = -s * (vy - 2.0 * (w * cy - z * cx + x * cz))
    vz = -s * (vz - 2.0 * (w * cz - x * cy + y * cx))
    return -x, -y, -z, w, vx, vy, vz, s


def compose_qts(qx, qy, qz, qw, tx, ty, tz, sc, x, y, z, w, vx, vy, vz, s):
    """``acc o step`` of two qts: ``t += sc R(q) v``, ``q = q q_step``, ``sc *= s``.

    ``_plan.evaluate_quat``'s accumulation (mirrored by the C evaluator):
    ``c = q_v x v``; ``tx + sc * (vx + 2.0 * (qw * cx + qy * cz - qz * cy))``; the
    Hamilton product ``qw * x + qx * w + qy * z - qz * y, ...`` in that order.
    """
    cx, cy, cz = qy * vz - qz * vy, qz * vx - qx * vz, qx * vy - qy * vx
    tx += sc * (vx + 2.0 * (qw * cx + qy * cz - qz * cy))
    ty += sc * (vy + 2.0 * (qw * cy + qz * cx - qx * cz))
    tz += sc * (vz + 2.0 * (qw * cz + qx * cy - qy * cx))
    return (qw * x + qx * w + qy * z - qz * y, qw * y - qx * z + qy * w + qz * x,
            qw * z + qx * y - qy * x + qz * w, qw * w - qx * x - qy * y - qz * z,
            tx, ty, tz, sc * s)


# --------------------------------------------------------------------------- roll, pitch, yaw
_PI = math.pi
_TWO_PI = 2.0 * math.pi
_HALF_PI = math.pi / 2
GIMBAL_EPS = 1e-7
"""Gimbal lock: the middle Euler angle within this of 0 or pi (the batch kernel's rule)."""


def quat_from_rpy(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """The unit quaternion ``(x, y, z, w)`` of ``Rz(yaw) Ry(pitch) Rx(roll)`` (fixed axes,
    radians): the product ``qz(yaw) qy(pitch) qx(roll)`` of the half-angle quaternions,
    written out.

    >>> [round(v, 12) for v in quat_from_rpy(0.0, 0.0, math.pi / 2)]
    [0.0, 0.0, 0.707106781187, 0.707106781187]
    """
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def rpy_from_quat(x: float, y: float, z: float, w: float) -> list[float]:
    """``[roll, pitch, yaw]`` of a quaternion: ``rotations.euler_from_quat("xyz", q,
    warn=False)`` step by step, bit for bit.

    Its steps for the extrinsic Tait-Bryan sequence ``xyz`` (axes i, j, k = 0, 1, 2,
    sign +1), in its order and on Python floats: normalise (the squares summed as
    ``(x*x + z*z) + (y*y + w*w)``, the batch einsum's order); the middle angle from the
    half-angle terms; at gimbal lock (middle angle within :data:`GIMBAL_EPS` of 0 or pi,
    i.e. pitch -+pi/2) yaw is 0 and roll takes the whole rotation; each angle wrapped by
    ``(a + pi) % 2pi - pi``. The two hypotenuses and three arctangents are numpy's (one
    call each): numpy's ``arctan2`` is its own SIMD code on some CPUs and differs from
    ``math.atan2`` in the last bit, and for an angle of +-pi that bit decides whether the
    wrap gives pi or -pi; with numpy's the answer is the batch path's, bit for bit.

    Examples
    --------
    >>> [round(a, 12) for a in rpy_from_quat(0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5))]
    [0.0, 0.0, 1.570796326795]
    """
    n = _sqrt((x * x + z * z) + (y * y + w * w))  # quat_normalize's einsum order
    x, y, z, w = x / n, y / n, z / n, w / n
    qa, qb, qc, qd = w - y, x + z, y + w, z - x
    h_cd, h_ab = np.hypot((qc, qa), (qd, qb)).tolist()
    half_mid, half_sum, half_diff = np.arctan2((h_cd, qb, qd), (h_ab, qa, qc)).tolist()
    mid = 2.0 * half_mid
    if abs(mid) <= GIMBAL_EPS:
        roll, yaw = 2.0 * half_sum, 0.0
    elif abs(mid - _PI) <= GIMBAL_EPS:
        roll, yaw = -(2.0 * half_diff), 0.0
    else:
        roll, yaw = half_sum - half_diff, half_sum + half_diff
    return [(roll + _PI) % _TWO_PI - _PI, (mid - _HALF_PI + _PI) % _TWO_PI - _PI,
            (yaw + _PI) % _TWO_PI - _PI]


def rpy_from_flat(f) -> list[float]:
    """``[roll, pitch, yaw]`` of a ``flat9``/``flat12`` rotation: :func:`quat_from_flat`,
    :func:`canonical`, then :func:`rpy_from_quat` (the batch path's
    ``euler_from_quat("xyz", T.as_quaternion())``, bit for bit).

    Examples
    --------
    >>> [round(a, 12) for a in rpy_from_flat((0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0))]
    [0.0, 0.0, 1.570796326795]
    """
    return rpy_from_quat(*canonical(*quat_from_flat(f)))
