"""Joint motion as array kernels: ``T_parent_child(q) = origin @ motion(axis, q)``, batched.

For a revolute or continuous joint with unit axis ``a`` and origin ``[R0 | t0]``,
Rodrigues' formula ``Rot(a, q) = cos q I + sin q [a]x + (1 - cos q) a a^T`` gives

    R0 Rot(a, q) = C + cos q (R0 - C) + sin q (R0 [a]x),  with C = R0 a a^T,

and for a prismatic joint ``[R0 | t0 + q R0 a]``. So every moving joint's matrix is one
affine combination ``P + cos q U + sin q V + q W`` of four constant (4, 4) arrays, and the
matrices of any set of joints are one batched product ``[1, cos q, sin q, q] @ basis``,
however many joints move.
"""

from __future__ import annotations

import math

import numpy as np

try:  # optional C build of the whole-arm product (framegraph/_ckernels.c joint_poses)
    from ._ckernels import joint_poses as _joint_poses_c
except ImportError:  # pragma: no cover - built without a C compiler
    _joint_poses_c = None

__all__ = ["JointKernel"]


def _skew(a) -> np.ndarray:
    x, y, z = a
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


class JointKernel:
    """The constant arrays of a list of moving joints ``(type, origin (4, 4), unit axis)``."""

    __slots__ = ("basis", "prismatic", "axes", "origins", "order")

    def __init__(self, joints):
        n = len(joints)
        P, U, V, W = (np.zeros((n, 4, 4)) for _ in range(4))
        self.prismatic = np.zeros(n, dtype=bool)
        self.axes = np.zeros((n, 3))
        self.origins = np.zeros((n, 4, 4))
        for i, (jtype, origin, axis) in enumerate(joints):
            R0, t0 = origin[:3, :3], origin[:3, 3]
            a = np.asarray(axis, dtype=np.float64)
            self.axes[i] = a
            self.origins[i] = origin
            P[i, 3, 3] = 1.0
            P[i, :3, 3] = t0
            if jtype == "prismatic":
                self.prismatic[i] = True
                P[i, :3, :3] = R0
                W[i, :3, 3] = R0 @ a
            else:
                C = R0 @ np.outer(a, a)
                P[i, :3, :3] = C
                U[i, :3, :3] = R0 - C
                V[i, :3, :3] = R0 @ _skew(a)
        # (n, 4, 16): joint i's matrix is [1, cos q, sin q, q] @ basis[i]
        self.basis = np.stack([P, U, V, W], axis=1).reshape(n, 4, 16)
        self.order = list(range(n))

    def matrices(self, index, q) -> np.ndarray:
        """``T_parent_child`` of the joints ``index`` (ints) at positions ``q``: (k, 4, 4).

        The result is one read-only array; its rows may be handed out as views.
        """
        cos, sin = math.cos, math.sin
        coef = np.array([(1.0, cos(x), sin(x), x) for x in q]).reshape(len(q), 4)
        out = (coef[:, None, :] @ self.basis[index]).reshape(len(q), 4, 4)
        out.setflags(write=False)
        return out

    def matrices_at(self, index, q) -> list[np.ndarray]:
        """``T_parent_child`` of the joints ``index`` (ints) at positions ``q[i]``, where
        ``q`` holds every joint's position (by joint index): a list of (4, 4) read-only
        arrays.

        When ``index`` names half the joints or more (a joint state of a whole arm), every
        joint's matrix is one product over the joints in order (no gather of the basis),
        and the ones asked for are picked; otherwise :meth:`matrices` of those alone. The
        float math of a joint is the same either way.
        """
        basis = self.basis
        n = len(basis)
        if 2 * len(index) < n or len(q) != n:
            return list(self.matrices(index, [q[i] for i in index]))
        cos, sin = math.cos, math.sin
        coef = []
        for x in q:
            coef += (1.0, cos(x), sin(x), x)
        out = np.matmul(np.array(coef).reshape(n, 1, 4), basis).reshape(n, 4, 4)
        out.setflags(write=False)
        rows = list(out)
        return rows if index == self.order else [rows[i] for i in index]

    def parts_at(self, index, q) -> list | None:
        """What :meth:`matrices_at` gives, as ``Sample._parts``: per joint
        ``((x, y, z, w), (tx, ty, tz), 1.0)``, the matrix's unit quaternion (as
        ``Sample.parts()`` computes it from that matrix) and its translation; computed in
        C in one pass (``framegraph/_ckernels.c``: the sum ``P + cos q U + sin q V + q W``
        per element in that order, numpy's product may differ by an ulp). None without
        the C build, or when :meth:`matrices_at` would take the joints alone.
        """
        n = len(self.basis)
        if _joint_poses_c is None or 2 * len(index) < n or len(q) != n \
                or q.__class__ is not list:
            return None
        parts = _joint_poses_c(self.basis, q)
        return parts if index == self.order else [parts[i] for i in index]

    def position(self, i: int, matrix, near: float = 0.0) -> float:
        """The position of joint ``i`` that gives ``matrix`` (its newest edge value).

        A prismatic position is exact; an angle is known modulo 2 pi, so the one nearest
        to ``near`` is returned.
        """
        m = np.asarray(matrix, dtype=np.float64)
        R0t = self.origins[i, :3, :3].T
        a = self.axes[i]
        if self.prismatic[i]:
            return float(a @ (R0t @ (m[:3, 3] - self.origins[i, :3, 3])))
        Rm = R0t @ m[:3, :3]  # Rot(a, q)
        sin_q = 0.5 * float(a @ np.array([Rm[2, 1] - Rm[1, 2], Rm[0, 2] - Rm[2, 0],
                                         Rm[1, 0] - Rm[0, 1]]))
        cos_q = 0.5 * (float(np.trace(Rm)) - 1.0)
        q = math.atan2(sin_q, cos_q)
        return q + 2.0 * math.pi * round((near - q) / (2.0 * math.pi))
