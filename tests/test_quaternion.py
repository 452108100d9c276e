"""Quaternions: Hamilton algebra, rotations, powers, slerp, scipy as an oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp
from strategies import (
    any_quaternions,
    assert_close,
    assert_rotation,
    assert_same_quat,
    axes,
    floats,
    point_batches,
    points,
    rotation_matrices,
    unit_quaternions,
)

import framegraph as fg
from framegraph import (
    InvalidInputError,
    Quaternion,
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

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
H = math.sqrt(0.5)


def hamilton_reference(p, q):
    """The notes' product written with numpy vector operations (independent of the kernel)."""
    v1, w1, v2, w2 = p[..., :3], p[..., 3:], q[..., :3], q[..., 3:]
    return np.concatenate([w1 * v2 + w2 * v1 + np.cross(v1, v2),
                           w1 * w2 - np.sum(v1 * v2, axis=-1, keepdims=True)], axis=-1)


def to_sf(q):
    """[x, y, z, w] -> [w, x, y, z]."""
    return np.asarray(q)[..., [3, 0, 1, 2]]


# --------------------------------------------------------------------------- Hamilton algebra
def test_unit_basis_products():
    i, j, k = np.eye(4)[:3]
    one = IDENTITY
    np.testing.assert_array_equal(quat_multiply(i, j), k)
    np.testing.assert_array_equal(quat_multiply(j, k), i)
    np.testing.assert_array_equal(quat_multiply(k, i), j)
    np.testing.assert_array_equal(quat_multiply(j, i), -k)
    for e in (i, j, k):  # i^2 = j^2 = k^2 = -1
        np.testing.assert_array_equal(quat_multiply(e, e), -one)
    np.testing.assert_array_equal(quat_multiply(quat_multiply(i, j), k), -one)  # ijk = -1


@given(any_quaternions(), any_quaternions())
def test_product_matches_notes_formula(p, q):
    assert_close(quat_multiply(p, q), hamilton_reference(p, q), atol=1e-12)
    assert_close((Quaternion(*p) * Quaternion(*q)).as_array(),
                 hamilton_reference(p, q), atol=1e-12)


@given(any_quaternions(), any_quaternions(), any_quaternions())
def test_product_is_associative(p, q, r):
    assert_close(quat_multiply(quat_multiply(p, q), r),
                 quat_multiply(p, quat_multiply(q, r)), atol=1e-11)


@given(any_quaternions(), any_quaternions())
def test_product_is_not_commutative(p, q):
    # p q - q p = 2 v1 x v2: the products agree exactly when the vector parts are parallel
    diff = quat_multiply(p, q) - quat_multiply(q, p)
    assert_close(diff[:3], 2 * np.cross(p[:3], q[:3]), atol=1e-12)
    assert abs(diff[3]) < 1e-12
    if np.linalg.norm(np.cross(p[:3], q[:3])) > 1e-3:
        assert not np.allclose(quat_multiply(p, q), quat_multiply(q, p), atol=1e-6)


@pytest.mark.parametrize("n", [5, 20_000])          # 20,000 rows cross the block size
def test_batched_kernels_match_scipy_and_the_single_row_path(n):
    rng = np.random.default_rng(n)
    P, Q = rng.normal(size=(n, 4)), rng.normal(size=(n, 4))
    assert_close(quat_multiply(P, Q), hamilton_reference(P, Q), atol=1e-12)
    assert_close(quat_multiply(P, Q[0]), hamilton_reference(P, Q[0]), atol=1e-12)
    U = P / np.linalg.norm(P, axis=1, keepdims=True)
    M = Rotation.from_quat(U).as_matrix()
    assert_close(matrix_from_quat(U), M, atol=1e-12)
    assert_close(quat_rotate(U, Q[:, :3]), Rotation.from_quat(U).apply(Q[:, :3]), atol=1e-12)
    M[:4] = [np.eye(3)] + [2 * np.outer(e, e) - np.eye(3) for e in np.eye(3)]   # 0 and pi
    got = quat_from_matrix(M)
    assert got.shape == (n, 4) and np.all(got[:, 3] >= 0)
    assert_close(matrix_from_quat(got), M, atol=1e-12)
    ref = Rotation.from_matrix(M).as_quat()
    assert_close(got, ref * np.sign(np.sum(got * ref, axis=1))[:, None], atol=1e-12)
    for k in (0, 1, 2, 3, n - 1):
        assert_close(quat_from_matrix(M[k]), got[k], atol=1e-15)


@given(any_quaternions())
def test_conjugate_and_inverse(q):
    np.testing.assert_array_equal(quat_conjugate(q), [-q[0], -q[1], -q[2], q[3]])
    inv = quat_inverse(q)
    assert_close(inv, quat_conjugate(q) / (q @ q), atol=1e-12)
    assert_close(quat_multiply(q, inv), IDENTITY, atol=1e-12)
    assert_close(quat_multiply(inv, q), IDENTITY, atol=1e-12)
    Q = Quaternion(*q)
    assert_close((Q * Q.inverse()).as_array(), IDENTITY, atol=1e-12)
    np.testing.assert_array_equal(Q.conjugate().as_array(), quat_conjugate(q))
    u = q / np.linalg.norm(q)                          # unit: inverse = conjugate
    assert_close(quat_inverse(u), quat_conjugate(u), atol=1e-12)


def test_zero_quaternion_has_no_inverse_normalisation_or_negative_power():
    with pytest.raises(InvalidInputError, match="zero quaternion"):
        quat_inverse([0, 0, 0, 0])
    with pytest.raises(InvalidInputError, match="zero quaternion"):
        quat_normalize([0, 0, 0, 0])
    with pytest.raises(InvalidInputError):
        Quaternion(0, 0, 0, 0).inverse()
    np.testing.assert_array_equal(quat_power([0, 0, 0, 0], 2), [0, 0, 0, 0])
    with pytest.raises(InvalidInputError, match="zero quaternion"):
        quat_power([0, 0, 0, 0], -1)


@given(any_quaternions(), any_quaternions())
def test_norm_is_sqrt_of_dot(p, q):
    assert quat_norm(q) == pytest.approx(math.sqrt(q @ q), rel=1e-12)
    assert Quaternion(*q).norm() == pytest.approx(math.sqrt(q @ q), rel=1e-12)
    assert quat_dot(p, q) == pytest.approx(p @ q, rel=1e-12, abs=1e-12)
    assert Quaternion(*p).dot(Quaternion(*q)) == pytest.approx(p @ q, rel=1e-12, abs=1e-12)
    # the norm is multiplicative |p q| = |p| |q|
    assert quat_norm(quat_multiply(p, q)) == pytest.approx(quat_norm(p) * quat_norm(q),
                                                           rel=1e-12)


def test_norm_is_not_the_notes_squared_norm():
    q = [0.0, 0.0, 0.0, 2.0]  # q . q = 4, |q| = 2
    assert quat_norm(q) == 2.0
    assert Quaternion(*q).norm() == 2.0
    assert quat_is_unit([0.0, 0.0, 0.0, 1.0 + 1e-9])
    assert not quat_is_unit(q)
    assert not Quaternion(*q).is_unit()


@given(any_quaternions())
def test_normalize(q):
    n = quat_normalize(q)
    assert quat_norm(n) == pytest.approx(1.0, abs=1e-12)
    assert_close(n * quat_norm(q), q, atol=1e-12)
    assert_close(Quaternion(*q).normalized().as_array(), n, atol=1e-15)


# --------------------------------------------------------------------------- rotation matrices
@given(unit_quaternions())
def test_matrix_from_quat_matches_scipy_and_is_rotation(q):
    R = matrix_from_quat(q)
    assert_rotation(R)
    assert_close(R, Rotation.from_quat(q).as_matrix(), atol=1e-12)
    assert_close(Quaternion(*q).to_matrix(), R, atol=0)


@given(unit_quaternions())
def test_both_matrix_forms_agree(q):
    assert_close(matrix_from_quat(q, form="symmetric"),
                 matrix_from_quat(q, form="rodrigues"), atol=1e-12)


@given(unit_quaternions())
def test_matrix_equals_notes_rodrigues_expression(q):
    v, w = q[:3], q[3]
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    assert_close(matrix_from_quat(q), np.eye(3) + 2 * w * K + 2 * K @ K,
                 atol=1e-12)


@given(unit_quaternions(), unit_quaternions())
def test_product_composes_rotations(p, q):
    # R(p q) = R(p) R(q)
    assert_close(matrix_from_quat(quat_multiply(p, q)),
                 matrix_from_quat(p) @ matrix_from_quat(q), atol=1e-12)
    expected = (Rotation.from_quat(p) * Rotation.from_quat(q)).as_quat()
    assert_same_quat(quat_multiply(p, q), expected, atol=1e-12)


@given(rotation_matrices())
def test_quat_from_matrix_matches_scipy(R):
    q = quat_from_matrix(R)
    assert quat_norm(q) == pytest.approx(1.0, abs=1e-12)
    assert q[3] >= 0
    assert_same_quat(q, Rotation.from_matrix(R).as_quat(), atol=1e-12)
    assert_close(matrix_from_quat(q), R, atol=1e-12)
    assert_close(Quaternion.from_matrix(R).as_array(), q, atol=0)


@given(unit_quaternions())
def test_quaternion_matrix_quaternion_round_trip_up_to_sign(q):
    back = quat_from_matrix(matrix_from_quat(q))
    assert_same_quat(back, q, atol=1e-12)
    if abs(q[3]) > 1e-9:     # at w = 0 the sign choice is a tie-break, not continuous
        assert_close(back, quat_canonical(q), atol=1e-12)


def test_matrix_from_quat_rejects_non_unit_and_unknown_form():
    with pytest.raises(InvalidInputError, match="unit norm"):
        matrix_from_quat([0.0, 0.0, 0.0, 2.0])
    with pytest.raises(InvalidInputError, match="form"):
        matrix_from_quat(IDENTITY, form="euler")
    with pytest.raises(InvalidInputError, match="unit norm"):
        Quaternion(0, 0, 0, 2).to_matrix()
    with pytest.raises(InvalidInputError, match="unit norm"):
        Quaternion(0, 0, 0, 2).rotate([1.0, 0.0, 0.0])


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_quat_from_matrix_at_pi_about_basis_axes(axis):
    n = np.eye(3)[axis]
    R = 2 * np.outer(n, n) - np.eye(3)      # rotation by pi about n
    q = quat_from_matrix(R)
    expected = np.zeros(4)
    expected[axis] = 1.0
    assert_same_quat(q, expected, atol=1e-15)
    assert_close(R @ q[:3], q[:3], atol=1e-15)
    assert_close(matrix_from_quat(q), R, atol=1e-15)


@given(axes())
def test_quat_from_matrix_at_pi_about_random_axes(n):
    R = 2 * np.outer(n, n) - np.eye(3)
    q = quat_from_matrix(R)
    assert abs(q[3]) < 1e-12                # w = cos(pi / 2) = 0
    assert_same_quat(q, np.concatenate([n, [0.0]]), atol=1e-12)
    assert_close(R @ q[:3], q[:3], atol=1e-12)
    assert_close(matrix_from_quat(q), R, atol=1e-12)


def test_quat_from_matrix_identity_and_rejects_non_rotations():
    np.testing.assert_array_equal(quat_from_matrix(np.eye(3)), IDENTITY)
    with pytest.raises(InvalidInputError, match="determinant"):
        quat_from_matrix(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InvalidInputError, match="orthonormal"):
        quat_from_matrix(np.diag([2.0, 1.0, 0.5]))


# --------------------------------------------------------------------------- rotating vectors
def test_pinned_90_degrees_about_z():
    q = Quaternion.from_axis_angle([0, 0, 1], 90, degrees=True)
    assert q.x == 0.0 and q.y == 0.0
    assert q.z == pytest.approx(H, abs=1e-15)
    assert q.w == pytest.approx(H, abs=1e-15)
    assert_close(q.rotate([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)
    assert_close(quat_from_axis_angle([0, 0, 5], np.pi / 2), [0, 0, H, H],
                 atol=1e-15)
    assert_close(Rotation.from_quat([0, 0, H, H]).as_rotvec(),
                 [0, 0, np.pi / 2], atol=1e-15)


@given(unit_quaternions(), point_batches())
def test_rotate_matches_scipy_and_matrix(q, pts):
    expected = Rotation.from_quat(q).apply(pts)
    assert_close(Quaternion(*q).rotate(pts), expected, atol=1e-11)
    assert_close(quat_rotate(q, pts), expected, atol=1e-11)
    assert_close(pts @ matrix_from_quat(q).T, expected, atol=1e-11)


@given(unit_quaternions(), points())
def test_rotate_equals_literal_conjugation(q, p):
    Q = Quaternion(*q)
    assert_close(Q.rotate(p), Q.rotate_by_conjugation(p), atol=1e-11)
    # and the conjugation literally: q [p, 0] q^-1, built with the reference product
    lit = hamilton_reference(hamilton_reference(q, np.concatenate([p, [0.0]])),
                             quat_conjugate(q))
    assert_close(Q.rotate_by_conjugation(p), lit[:3], atol=1e-11)
    assert abs(lit[3]) < 1e-11


@given(unit_quaternions(), unit_quaternions(), points())
def test_successive_rotations(p, q, x):
    # p q N (p q)^-1 = p (q N q^-1) p^-1
    P, Q = Quaternion(*p), Quaternion(*q)
    assert_close((P * Q).normalized().rotate(x), P.rotate(Q.rotate(x)),
                 atol=1e-10)
    assert_close(Q.inverse().rotate(Q.rotate(x)), x, atol=1e-10)


# --------------------------------------------------------------------------- double cover
@given(unit_quaternions(), points())
def test_double_cover(q, p):
    assert_close(matrix_from_quat(-q), matrix_from_quat(q), atol=1e-15)
    assert_close(quat_rotate(-q, p), quat_rotate(q, p), atol=1e-12)
    assert quat_angle(q, -q) == pytest.approx(0.0, abs=1e-7)
    assert Quaternion(*q).isclose(-Quaternion(*q))
    assert not Quaternion(*q).isclose(-Quaternion(*q), rotation=False)


@given(any_quaternions())
def test_canonical_has_non_negative_w_and_same_rotation(q):
    c = quat_canonical(q)
    assert c[3] >= 0
    assert np.array_equal(c, q) or np.array_equal(c, -q)
    np.testing.assert_array_equal(Quaternion(*q).canonical().as_array(), c)
    np.testing.assert_array_equal(quat_canonical(-q), c)   # a choice function on {q, -q}


def test_canonical_tie_break_at_w_zero():
    np.testing.assert_array_equal(quat_canonical([-1.0, 0.0, 0.0, 0.0]), [1, 0, 0, 0])
    np.testing.assert_array_equal(quat_canonical([0.0, -0.6, 0.8, 0.0]), [0, 0.6, -0.8, 0])
    np.testing.assert_array_equal(quat_canonical([0.0, 0.6, -0.8, 0.0]), [0, 0.6, -0.8, 0])
    np.testing.assert_array_equal(quat_canonical([0.0, 0.0, -1.0, 0.0]), [0, 0, 1, 0])
    np.testing.assert_array_equal(quat_canonical([0.3, 0.0, 0.0, -0.9]), [-0.3, 0, 0, 0.9])


# --------------------------------------------------------------------------- quat_angle
@given(unit_quaternions(), unit_quaternions())
def test_quat_angle_matches_scipy(p, q):
    expected = (Rotation.from_quat(p).inv() * Rotation.from_quat(q)).magnitude()
    a = quat_angle(p, q)
    assert 0.0 <= a <= np.pi
    assert a == pytest.approx(expected, abs=1e-7)
    assert quat_angle(q, p) == pytest.approx(a, abs=1e-12)
    assert Quaternion(*p).angle_to(Quaternion(*q), degrees=True) == pytest.approx(
        np.rad2deg(a), abs=1e-9)


@given(unit_quaternions(), axes(), floats(1e-12, 1e-6))
def test_quat_angle_is_accurate_for_tiny_angles(q, n, eps):
    r = quat_multiply(q, quat_from_axis_angle(n, eps))
    assert quat_angle(q, r) == pytest.approx(eps, rel=1e-6)


# --------------------------------------------------------------------------- axis-angle
@given(axes(), floats(0.0, np.pi))
def test_axis_angle_round_trip(n, theta):
    q = quat_from_axis_angle(n, theta)
    assert_close(q, np.concatenate([np.sin(theta / 2) * n, [np.cos(theta / 2)]]),
                 atol=1e-15)
    assert_close(q, Rotation.from_rotvec(theta * n).as_quat(), atol=1e-12)
    axis, angle = axis_angle_from_quat(q)
    assert angle == pytest.approx(theta, abs=1e-7)
    if theta > 1e-6:
        assert_close(axis, n, atol=1e-7)
    assert np.linalg.norm(axis) == pytest.approx(1.0)


def test_axis_angle_from_quat_identity_and_degrees():
    axis, angle = axis_angle_from_quat(IDENTITY)
    assert angle == 0.0 and np.linalg.norm(axis) == pytest.approx(1.0)
    axis, angle = Quaternion.from_axis_angle([0, 1, 0], 270, degrees=True).to_axis_angle(
        degrees=True)
    # 270 about +y is 90 about -y (angle folded into [0, 180])
    assert angle == pytest.approx(90.0)
    assert_close(axis, [0, -1, 0], atol=1e-12)


# --------------------------------------------------------------------------- powers
@given(any_quaternions(), st.integers(-6, 6))
def test_integer_power_equals_repeated_product(q, n):
    expected = IDENTITY.copy()
    factor = q if n >= 0 else quat_inverse(q)
    for _ in range(abs(n)):
        expected = hamilton_reference(expected, factor)
    scale = max(1.0, float(np.linalg.norm(expected)))
    assert_close(quat_power(q, n), expected, atol=1e-10 * scale)
    assert_close((Quaternion(*q) ** n).as_array(), expected, atol=1e-10 * scale)


@given(unit_quaternions(), floats(-3.0, 3.0))
def test_real_power_rotates_by_n_theta_about_same_axis(q, n):
    v = q[:3]
    s = np.linalg.norm(v)
    assume(s > 1e-3)
    theta = 2 * math.atan2(s, q[3])          # principal angle of q, in [0, 2 pi]
    u = v / s
    expected = Rotation.from_rotvec(n * theta * u).as_matrix()
    qn = quat_power(q, n)
    assert quat_norm(qn) == pytest.approx(1.0, abs=1e-12)
    assert_close(matrix_from_quat(qn), expected, atol=1e-10)
    # the axis stays on the line of u
    if abs(np.sin(n * theta / 2)) > 1e-6:
        assert_close(np.cross(qn[:3], u), 0, atol=1e-10)


def test_square_doubles_the_angle():
    q = Quaternion.from_axis_angle([1, 2, 3], 0.4)
    assert (q ** 2).isclose(Quaternion.from_axis_angle([1, 2, 3], 0.8), atol=1e-12)
    assert (q ** 0.5).isclose(Quaternion.from_axis_angle([1, 2, 3], 0.2), atol=1e-12)
    assert (q ** 0) == Quaternion.identity()


# --------------------------------------------------------------------------- slerp
@given(unit_quaternions(), unit_quaternions())
def test_slerp_endpoints(p, q):
    assert_close(quat_slerp(p, q, 0.0), p, atol=1e-12)
    assert_same_quat(quat_slerp(p, q, 1.0), q, atol=1e-9)
    assert_close(quat_slerp(p, q, 1.0, shortest=False), q, atol=1e-9)
    assert Quaternion(*p).slerp(Quaternion(*q), 1.0).isclose(Quaternion(*q), atol=1e-9)


@given(unit_quaternions(), unit_quaternions(), floats(0.0, 1.0), floats(0.0, 1.0))
def test_slerp_has_constant_angular_speed(p, q, t1, t2):
    total = quat_angle(p, q)
    a, b = quat_slerp(p, q, t1), quat_slerp(p, q, t2)
    assert quat_norm(a) == pytest.approx(1.0, abs=1e-12)
    assert quat_angle(p, a) == pytest.approx(t1 * total, abs=1e-7)
    assert quat_angle(a, b) == pytest.approx(abs(t2 - t1) * total, abs=1e-7)


@given(unit_quaternions(), unit_quaternions(), floats(0.0, 1.0))
def test_slerp_matches_scipy(p, q, t):
    assume(quat_angle(p, q) < np.pi - 1e-3)      # the short arc is unique
    ref = Slerp([0.0, 1.0], Rotation.from_quat([p, q]))([t]).as_quat()[0]
    assert_same_quat(quat_slerp(p, q, t), ref, atol=1e-9)


def test_slerp_batched_t_and_equals_power_form():
    p = quat_from_axis_angle([0, 0, 1], 0.2)
    q = quat_from_axis_angle([1, 1, 0], 1.4)
    ts = np.linspace(0, 1, 7)
    out = quat_slerp(p, q, ts)
    assert out.shape == (7, 4)
    rel = quat_multiply(quat_conjugate(p), q)   # slerp = p (p^-1 q)^t
    for t, o in zip(ts, out, strict=True):
        assert_close(o, quat_multiply(p, quat_power(rel, t)), atol=1e-12)


# --------------------------------------------------------------------------- scalar_first
@given(unit_quaternions(), unit_quaternions())
def test_scalar_first_round_trips(p, q):
    assert_close(quat_multiply(to_sf(p), to_sf(q), scalar_first=True),
                 to_sf(quat_multiply(p, q)), atol=0)
    np.testing.assert_array_equal(Quaternion.from_array(to_sf(q), scalar_first=True).as_array(),
                                  q)
    np.testing.assert_array_equal(Quaternion(*q).as_array(scalar_first=True), to_sf(q))
    assert_close(matrix_from_quat(to_sf(q), scalar_first=True),
                 matrix_from_quat(q), atol=0)
    R = matrix_from_quat(q)
    assert_close(quat_from_matrix(R, scalar_first=True),
                 Rotation.from_matrix(R).as_quat(canonical=True,
                                                               scalar_first=True), atol=1e-12)
    assert_close(quat_inverse(to_sf(q), scalar_first=True),
                 to_sf(quat_inverse(q)), atol=0)
    np.testing.assert_array_equal(quat_conjugate(to_sf(q), scalar_first=True),
                                  to_sf(quat_conjugate(q)))


def test_scalar_first_pinned():
    # [w, x, y, z] = [sqrt(.5), 0, 0, sqrt(.5)] is 90 degrees about z
    assert_close(quat_rotate([H, 0, 0, H], [1.0, 0, 0], scalar_first=True),
                 [0, 1, 0], atol=1e-15)
    assert_close(quat_from_axis_angle([0, 0, 1], np.pi / 2, scalar_first=True),
                 [H, 0, 0, H], atol=1e-15)


# --------------------------------------------------------------------------- the value type
def test_quaternion_value_semantics():
    q = Quaternion(1.0, 2.0, 3.0, 4.0)
    assert (q.x, q.y, q.z, q.w) == (1.0, 2.0, 3.0, 4.0)
    assert q.as_dict() == {"x": 1.0, "y": 2.0, "z": 3.0, "w": 4.0}
    assert Quaternion() == Quaternion.identity()
    assert q == Quaternion(1, 2, 3, 4) and hash(q) == hash(Quaternion(1, 2, 3, 4))
    assert (2 * q).as_array().tolist() == [2, 4, 6, 8] == (q * 2).as_array().tolist()
    v = q.vector
    v[0] = 99.0
    assert q.x == 1.0
    a = q.as_array()
    a[0] = 99.0
    assert q.x == 1.0
    with pytest.raises(AttributeError):
        q.x = 5.0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_quaternions_rejected_naming_argument(bad):
    cases = [
        ("quaternion", lambda: Quaternion(0.0, bad, 0.0, 1.0)),
        ("quaternion", lambda: Quaternion.from_array([0.0, 0.0, bad, 1.0])),
        ("q", lambda: quat_normalize([bad, 0, 0, 1])),
        ("p", lambda: quat_multiply([bad, 0, 0, 1], IDENTITY)),
        ("q", lambda: quat_multiply(IDENTITY, [bad, 0, 0, 1])),
        ("angle", lambda: quat_from_axis_angle([0, 0, 1], bad)),
        ("axis", lambda: quat_from_axis_angle([bad, 0, 1], 0.1)),
        ("t", lambda: quat_slerp(IDENTITY, IDENTITY, bad)),
        ("n", lambda: quat_power(IDENTITY, bad)),
        ("vectors", lambda: quat_rotate(IDENTITY, [bad, 0, 0])),
        ("matrix", lambda: quat_from_matrix(np.where(np.eye(3) == 1, bad, 0.0))),
    ]
    for name, call in cases:
        with pytest.raises(ValueError, match=rf"^{name} must (contain only finite|be finite)"):
            call()


def test_wrong_shapes_name_expected_shape():
    with pytest.raises(InvalidInputError, match=r"\(\.\.\., 4\)"):
        quat_multiply([1.0, 2.0, 3.0], IDENTITY)
    with pytest.raises(InvalidInputError, match=r"\(\.\.\., 3\)"):
        quat_rotate(IDENTITY, [1.0, 2.0])
    with pytest.raises(InvalidInputError, match=r"\(4,\)"):
        Quaternion.from_array([1.0, 2.0, 3.0, 4.0, 5.0])
    with pytest.raises(InvalidInputError, match=r"3, 3\); got shape \(4, 4\)"):
        Quaternion.from_matrix(np.eye(4))
    with pytest.raises(InvalidInputError, match="non-zero"):
        quat_from_axis_angle([0, 0, 0], 1.0)
    with pytest.raises(InvalidInputError):
        Quaternion("a", 0, 0, 1)


def test_slerp_the_long_way_between_opposite_quaternions_is_an_error():
    q = np.array([0.0, 0.0, 0.6, 0.8])
    with pytest.raises(InvalidInputError, match="opposite quaternions"):
        quat_slerp(q, -q, 0.5, shortest=False)
    assert_close(quat_slerp(q, -q, [0.0, 1.0], shortest=False), np.stack([q, -q]), atol=0)


def test_quat_angle_in_degrees():
    p = fg.quat_from_axis_angle([0, 0, 1], 0.0)
    q = fg.quat_from_axis_angle([0, 0, 1], 30, degrees=True)
    assert fg.quat_angle(p, q, degrees=True) == pytest.approx(30.0, abs=1e-9)


def test_quat_multiply_shape_mismatch_names_both_shapes():
    with pytest.raises(fg.InvalidInputError, match=r"\(2, 4\) and \(3, 4\)"):
        fg.quat_multiply(np.zeros((2, 4)), np.zeros((3, 4)))
