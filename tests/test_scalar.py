"""framegraph._scalar: the scalar float forms, against the batch kernels, scipy, and the
hot-path code whose operation order they keep bit for bit (history.py, _plan.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp
from strategies import floats, rotation_matrices, translations, unit_quaternions

from framegraph import Transform, TransformKind, _kernels, _scalar, euler_from_quat
from framegraph import history as history_module

try:  # the resolver's module before and after issue 10's rebuild
    from framegraph import _plan as _resolver_module
except ImportError:  # pragma: no cover - after the rebuild
    from framegraph import _evaluate as _resolver_module



def _flat12(R, t, s=1.0):
    return tuple(np.hstack([s * np.asarray(R), np.asarray(t)[:, None]]).ravel().tolist())


def _mat(f):
    return np.array(f + (0.0, 0.0, 0.0, 1.0)).reshape(4, 4) if len(f) == 12 else \
        np.array(f).reshape(3, 3)


@given(unit_quaternions())
def test_quat_to_flat9_is_the_batch_kernels_matrix(q):
    ref = _kernels.to_matrix(q[None])[0]
    assert np.abs(_mat(_scalar.quat_to_flat9(*q.tolist())) - ref).max() <= 4e-16 * 4
    assert np.allclose(_mat(_scalar.quat_to_flat9(*q.tolist())),
                       Rotation.from_quat(q).as_matrix(), rtol=0, atol=1e-15)


@given(unit_quaternions(), translations(), floats(0.1, 10.0))
def test_qts_to_flat12_is_s_r_t(q, t, s):
    f = _scalar.qts_to_flat12(*q.tolist(), *t.tolist(), s)
    ref = _flat12(Rotation.from_quat(q).as_matrix(), t, s)
    assert np.allclose(f, ref, rtol=0, atol=1e-14 * s)
    assert _scalar.qts_to_flat12(*q.tolist(), 0.0, 0.0, 0.0, 1.0)[:3] == \
        _scalar.quat_to_flat9(*q.tolist())[:3]
    old = getattr(history_module, "qts_matrix", None)  # history's 4x4 form, if it has one
    if old is not None:
        assert tuple(old(*q.tolist(), *t.tolist(), s)[:3].ravel().tolist()) == f


@given(rotation_matrices())
def test_quat_from_rows_is_shepperd_with_w_nonnegative(R):
    q = _scalar.quat_from_rows(R.tolist())
    assert q[3] >= 0 and abs(math.fsum(v * v for v in q) - 1.0) <= 1e-15
    assert np.allclose(_mat(_scalar.quat_to_flat9(*q)), R, rtol=0, atol=1e-14)
    assert _scalar.quat_from_flat(_flat12(R, [1, 2, 3])) == q
    assert _scalar.quat_from_flat(tuple(R.ravel().tolist())) == q


@given(rotation_matrices())
def test_rpy_from_flat_is_the_batch_path_bit_for_bit(R):
    q = Transform.from_rotation_matrix(R).as_quaternion()
    assert _scalar.rpy_from_flat(tuple(R.ravel().tolist())) == \
        euler_from_quat("xyz", q, warn=False).tolist()


@given(rotation_matrices(), translations(), floats(0.1, 10.0))
def test_invert_flat_is_the_inverse_and_plans_arithmetic(R, t, s):
    for sim, f in ((False, _flat12(R, t)), (True, _flat12(R, t, s))):
        inv = _scalar.invert_flat(f, similarity=sim)
        assert np.allclose(_mat(inv) @ _mat(f), np.eye(4), rtol=0, atol=1e-12)
        kind = TransformKind.SIMILARITY if sim else TransformKind.RIGID
        old = getattr(_resolver_module, "invert_flat", None)
        if old is not None and old is not _scalar.invert_flat:
            assert old(f, kind)[0] == inv  # the same floats, bit for bit


@given(rotation_matrices(), translations(), rotation_matrices(), translations())
def test_compose_flat_is_the_product(R1, t1, R2, t2):
    a, b = _flat12(R1, t1), _flat12(R2, t2)
    assert np.allclose(_mat(_scalar.compose_flat(a, b)), _mat(a) @ _mat(b), rtol=0,
                       atol=1e-13)


@given(rotation_matrices(), floats(0.0, 1e-6))
def test_orth_residual_is_the_frobenius_norm_of_rtr_minus_i(R, noise):
    M = R + noise * np.arange(9.0).reshape(3, 3) / 9
    ref = np.linalg.norm(M.T @ M - np.eye(3))
    assert abs(_scalar.orth_residual(tuple(M.ravel().tolist())) - ref) <= 1e-15
    assert _scalar.orth_residual(_flat12(M, [1, 2, 3])) == \
        _scalar.orth_residual(tuple(M.ravel().tolist()))


@given(unit_quaternions(), unit_quaternions(), floats(0.0, 1.0))
def test_slerp_matches_scipy_and_both_forms_agree(a, b, u):
    q = _scalar.slerp(a.tolist(), b.tolist(), u)
    ref = Slerp([0.0, 1.0], Rotation.from_quat([a, b]))(u).as_quat()
    assert abs(abs(np.dot(q, ref)) - 1.0) <= 1e-12
    bx, by, bz, bw, omega, inv_so = _scalar.slerp_constants(a.tolist(), b.tolist())
    q2 = _scalar.slerp_at(*a.tolist(), bx, by, bz, bw, omega, inv_so, u)
    assert np.allclose(q, q2, rtol=0, atol=1e-12)


def test_slerp_is_a_normalised_lerp_above_the_threshold():
    a = (0.0, 0.0, 0.0, 1.0)
    b = (0.0, 0.0, math.sin(1e-5), math.cos(1e-5))
    assert sum(x * y for x, y in zip(a, b, strict=True)) > _scalar.NLERP_ABOVE
    assert _scalar.slerp_constants(a, b)[4:] == (None, None)
    x, y, z, w = (0.5 * a[i] + 0.5 * b[i] for i in range(4))
    n = math.sqrt(x * x + y * y + z * z + w * w)
    assert _scalar.slerp(a, b, 0.5) == (x / n, y / n, z / n, w / n)


@given(unit_quaternions(), translations(), floats(0.5, 2.0), unit_quaternions(),
       translations(), floats(0.5, 2.0), floats(0.0, 1.0))
def test_interpolation_is_historys_bit_for_bit(qa, ta, sa, qb, tb, sb, u):
    pa = (tuple(qa.tolist()), tuple(ta.tolist()), sa)
    pb = (tuple(qb.tolist()), tuple(tb.tolist()), sb)
    f = _scalar.interpolate_qts_flat(pa, pb, u)
    R = Slerp([0.0, 1.0], Rotation.from_quat([qa, qb]))(u).as_matrix()
    s = sa + u * (sb - sa)
    assert np.allclose(f, _flat12(R, ta + u * (tb - ta), s), rtol=0, atol=1e-9)
    old = getattr(history_module, "_interpolate_rigid_flat", None)
    if old is not None and old is not _scalar.interpolate_qts_flat:
        assert old(pa, pb, u) == f


@given(unit_quaternions(), translations(), floats(0.5, 2.0), unit_quaternions(),
       translations(), floats(0.5, 2.0))
def test_qts_inverse_and_composition_are_the_matrix_ones(q1, t1, s1, q2, t2, s2):
    a = (*q1.tolist(), *t1.tolist(), s1)
    b = (*q2.tolist(), *t2.tolist(), s2)
    Ma, Mb = _mat(_scalar.qts_to_flat12(*a)), _mat(_scalar.qts_to_flat12(*b))
    inv = _scalar.invert_qts(*a)
    assert np.allclose(_mat(_scalar.qts_to_flat12(*inv)), np.linalg.inv(Ma), rtol=0,
                       atol=1e-12)
    c = _scalar.compose_qts(*a, *b)
    assert np.allclose(_mat(_scalar.qts_to_flat12(*c)), Ma @ Mb, rtol=0, atol=1e-12)


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0, -1.0), (-1.0, 0.0, 0.0, 0.0),
                               (0.0, -0.6, 0.8, 0.0), (0.0, 0.0, -1.0, 0.0)])
def test_canonical_is_the_batch_kernels_sign_rule(q):
    assert _scalar.canonical(*q) == tuple(_kernels.canonical(np.array(q)).tolist())


@given(st.sampled_from([0.0, math.pi / 2, -math.pi / 2]), floats(-3.0, 3.0))
def test_rpy_at_gimbal_lock_is_the_batch_paths(pitch, yaw):
    q = Rotation.from_euler("xyz", [0.3, pitch, yaw]).as_quat()
    assert _scalar.rpy_from_quat(*q.tolist()) == euler_from_quat("xyz", q, warn=False).tolist()
