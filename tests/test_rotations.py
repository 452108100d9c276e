"""Rotation matrices and conversions: Euler (all 24 sequences), rpy, axis-angle, rotvec.

scipy.spatial.transform.Rotation is the oracle; pinned values come from the notes'
matrices (section D) worked by hand.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from strategies import (
    EULER_SEQS,
    PROPER_SEQS,
    TAIT_BRYAN_SEQS,
    angles,
    assert_angles_close,
    assert_close,
    assert_rotation,
    assert_same_quat,
    axes,
    floats,
    rotation_matrices,
    rotvecs,
    unit_quaternions,
    vectors,
)

import framegraph as fg
from framegraph import (
    GimbalLockWarning,
    InvalidInputError,
    InvalidTransformError,
    Quaternion,
    axis_angle_from_matrix,
    check_rotation,
    euler_from_matrix,
    euler_from_quat,
    is_rotation,
    matrix_from_axis_angle,
    matrix_from_euler,
    matrix_from_quat,
    matrix_from_rotvec,
    matrix_from_rpy,
    nearest_rotation,
    quat_from_euler,
    quat_from_rotvec,
    rot2d,
    rot2d_homogeneous,
    rot_x,
    rot_y,
    rot_z,
    rotvec_from_matrix,
    rotvec_from_quat,
    rpy_from_matrix,
    skew,
    translation2d,
)

EX, EY, EZ = np.eye(3)
ELEMENTARY = {"x": rot_x, "y": rot_y, "z": rot_z}


def euler_angles_away_from_lock(seq: str):
    """First/third in [-pi, pi]; second at least 0.05 rad from the singular values."""
    if seq.lower()[0] == seq.lower()[2]:
        middle = floats(0.05, np.pi - 0.05)
    else:
        middle = floats(-np.pi / 2 + 0.05, np.pi / 2 - 0.05)
    return st.tuples(angles(), middle, angles()).map(np.array)


# --------------------------------------------------------------------------- constructors
@given(angles())
def test_elementary_rotations_match_notes_and_scipy(a):
    c, s = math.cos(a), math.sin(a)
    assert_close(rot_x(a), [[1, 0, 0], [0, c, -s], [0, s, c]], atol=0)
    assert_close(rot_y(a), [[c, 0, s], [0, 1, 0], [-s, 0, c]], atol=0)
    assert_close(rot_z(a), [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=0)
    for name, f in ELEMENTARY.items():
        assert_close(f(a), Rotation.from_euler(name, a).as_matrix(), atol=1e-15)
        assert_close(f(np.rad2deg(a), degrees=True), f(a), atol=1e-15)


def test_pinned_quarter_turns():
    assert_close(rot_z(90, degrees=True) @ EX, EY, atol=1e-15)   # x -> y
    assert_close(rot_x(90, degrees=True) @ EY, EZ, atol=1e-15)   # y -> z
    assert_close(rot_y(90, degrees=True) @ EZ, EX, atol=1e-15)   # z -> x
    assert_close(rot_z(np.pi / 2), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


def test_notes_rotations_do_not_commute():
    # notes section L: Rx(90) Ry(90) != Ry(90) Rx(90). By hand, Ry(90) e_x = -e_z and
    # Rx(90) (-e_z) = e_y, while Rx(90) e_x = e_x and Ry(90) e_x = -e_z.
    a = rot_x(90, degrees=True) @ rot_y(90, degrees=True)
    b = rot_y(90, degrees=True) @ rot_x(90, degrees=True)
    assert not np.allclose(a, b, atol=1e-6)
    assert_close(a, [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-15)
    assert_close(b, [[0, 1, 0], [0, 0, -1], [-1, 0, 0]], atol=1e-15)
    assert_close(a @ EX, EY, atol=1e-15)
    assert_close(b @ EX, -EZ, atol=1e-15)


@given(st.sampled_from(EULER_SEQS), vectors(3, -7.0, 7.0))
def test_every_constructor_returns_a_rotation(seq, v):
    a = float(v[0])
    for R in (rot_x(a), rot_y(a), rot_z(a), matrix_from_euler(seq, v), matrix_from_rpy(v),
              matrix_from_rotvec(v), Quaternion.from_euler(seq, v).to_matrix(),
              Quaternion.from_rpy(v).to_matrix(), Quaternion.from_rotvec(v).to_matrix(),
              matrix_from_quat(quat_from_euler(seq, v)), nearest_rotation(np.outer(v, v) + 1)):
        assert_rotation(R)
    if np.linalg.norm(v) > 1e-3:
        assert_rotation(matrix_from_axis_angle(v, a))
        assert_rotation(matrix_from_axis_angle(v, a, form="outer"))


def test_batched_constructors():
    a = np.linspace(-3, 3, 5)
    assert rot_x(a).shape == (5, 3, 3)
    for k in range(5):
        np.testing.assert_array_equal(rot_x(a)[k], rot_x(a[k]))
    angs = np.stack([a, a / 2, -a], axis=1)
    assert_close(matrix_from_euler("zyx", angs),
                 Rotation.from_euler("zyx", angs).as_matrix(), atol=1e-14)


@given(vectors(3))
def test_skew_is_the_cross_product_matrix(v):
    for u in np.eye(3):
        assert_close(skew(v) @ u, np.cross(v, u), atol=0)
    np.testing.assert_array_equal(skew(v).T, -skew(v))


# --------------------------------------------------------------------------- Euler / rpy
@pytest.mark.parametrize("seq", EULER_SEQS)
@given(ang=vectors(3, -2 * np.pi, 2 * np.pi))
def test_matrix_from_euler_matches_scipy(seq, ang):
    assert_close(matrix_from_euler(seq, ang),
                 Rotation.from_euler(seq, ang).as_matrix(), atol=1e-14)
    assert_same_quat(quat_from_euler(seq, ang), Rotation.from_euler(seq, ang).as_quat(),
                     atol=1e-14)
    assert_close(matrix_from_euler(seq, np.rad2deg(ang), degrees=True),
                 matrix_from_euler(seq, ang), atol=1e-14)


@pytest.mark.parametrize("seq", EULER_SEQS)
@given(data=st.data())
def test_euler_from_matrix_matches_scipy_away_from_gimbal_lock(seq, data):
    ang = data.draw(euler_angles_away_from_lock(seq))
    R = Rotation.from_euler(seq, ang)
    with warnings.catch_warnings():
        warnings.simplefilter("error", GimbalLockWarning)     # no lock, so no warning
        got = euler_from_matrix(seq, R.as_matrix())
    assert_angles_close(got, R.as_euler(seq), atol=1e-9)
    assert_angles_close(got, ang, atol=1e-9)           # unique in range away from lock
    assert_angles_close(euler_from_quat(seq, R.as_quat()), ang, atol=1e-9)
    assert_same_quat(Quaternion.from_euler(seq, ang).as_array(), R.as_quat(), atol=1e-12)
    assert_close(euler_from_matrix(seq, R.as_matrix(), degrees=True),
                 np.rad2deg(got), atol=1e-9)


@pytest.mark.parametrize("seq", EULER_SEQS)
@given(R=rotation_matrices())
def test_euler_round_trip_reconstructs_any_matrix(seq, R):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", GimbalLockWarning)
        got = euler_from_matrix(seq, R)
    locked = any(issubclass(w.category, GimbalLockWarning) for w in caught)
    assert np.isfinite(got).all()
    assert np.all(np.abs(got) <= np.pi + 1e-12)
    if seq in PROPER_SEQS:
        assert 0.0 <= got[1] <= np.pi
    else:
        assert abs(got[1]) <= np.pi / 2 + 1e-12
    # within the lock threshold (second angle within 1e-7 of singular) the dropped third
    # angle costs an error of that order; elsewhere the reconstruction is exact
    assert_close(matrix_from_euler(seq, got), R, atol=2e-7 if locked else 1e-9)


def test_scipy_case_rule_and_notes_euler_zyx():
    a, b, c = 0.3, -0.7, 1.9
    # lowercase extrinsic: "xyz" (a, b, c) = Rz(c) Ry(b) Rx(a); uppercase intrinsic:
    # "XYZ" (a, b, c) = Rx(a) Ry(b) Rz(c), which is the notes' "Euler zyx"
    assert_close(matrix_from_euler("xyz", [a, b, c]),
                 rot_z(c) @ rot_y(b) @ rot_x(a), atol=1e-15)
    assert_close(matrix_from_euler("XYZ", [a, b, c]),
                 rot_x(a) @ rot_y(b) @ rot_z(c), atol=1e-15)
    assert_close(matrix_from_euler("zyx", [c, b, a]),
                 matrix_from_euler("XYZ", [a, b, c]), atol=1e-15)


@given(vectors(3, -np.pi, np.pi))
def test_rpy_is_extrinsic_xyz(rpy):
    R = matrix_from_rpy(rpy)
    assert_close(R, rot_z(rpy[2]) @ rot_y(rpy[1]) @ rot_x(rpy[0]), atol=1e-15)
    assert_close(R, Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-14)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GimbalLockWarning)
        back = rpy_from_matrix(R)
    assert abs(back[1]) <= np.pi / 2 + 1e-12
    assert_close(matrix_from_rpy(back), R, atol=1e-9)
    assert_close(Quaternion.from_rpy(rpy).to_matrix(), R, atol=1e-12)


def test_rpy_pinned():
    # yaw of 90 degrees alone turns x into y; pitch of 90 turns z into x
    assert_close(matrix_from_rpy([0, 0, 90], degrees=True) @ EX, EY, atol=1e-15)
    assert_close(matrix_from_rpy([0, 90, 0], degrees=True) @ EZ, EX, atol=1e-15)
    assert_close(rpy_from_matrix(rot_z(0.5) @ rot_y(0.25) @ rot_x(-1.0)),
                 [-1.0, 0.25, 0.5], atol=1e-12)


# --------------------------------------------------------------------------- gimbal lock
def _check_locked(seq, R, middle):
    with pytest.warns(GimbalLockWarning, match="gimbal lock"):
        got = euler_from_matrix(seq, R)
    assert np.isfinite(got).all()
    assert got[2] == 0.0                                   # third angle set to 0
    assert_angles_close(got[1], middle, atol=1e-7)
    assert_close(matrix_from_euler(seq, got), R, atol=1e-9)
    with pytest.warns(GimbalLockWarning):
        gq = euler_from_quat(seq, Rotation.from_matrix(R).as_quat())
    assert_close(matrix_from_euler(seq, gq), R, atol=1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        euler_from_matrix(seq, R, warn=False)              # opt-out is silent


@pytest.mark.parametrize("seq", TAIT_BRYAN_SEQS)
@pytest.mark.parametrize("middle", [np.pi / 2, -np.pi / 2])
@given(a=angles(), c=angles())
def test_gimbal_lock_tait_bryan(seq, middle, a, c):
    _check_locked(seq, Rotation.from_euler(seq, [a, middle, c]).as_matrix(), middle)


@pytest.mark.parametrize("seq", PROPER_SEQS)
@pytest.mark.parametrize("middle", [0.0, np.pi])
@given(a=angles(), c=angles())
def test_gimbal_lock_proper(seq, middle, a, c):
    _check_locked(seq, Rotation.from_euler(seq, [a, middle, c]).as_matrix(), middle)


def test_gimbal_lock_pinned_pitch_90():
    R = matrix_from_rpy([0.4, np.pi / 2, 0.1])
    with pytest.warns(GimbalLockWarning):
        rpy = rpy_from_matrix(R)
    assert rpy[2] == 0.0 and rpy[1] == pytest.approx(np.pi / 2)
    assert_close(matrix_from_rpy(rpy), R, atol=1e-12)
    with pytest.warns(GimbalLockWarning):
        ident = euler_from_matrix("zxz", np.eye(3))
    np.testing.assert_array_equal(ident, [0.0, 0.0, 0.0])


@pytest.mark.parametrize("seq", ["xyy", "xYz", "abc", "xy", "xyzx", 123, "XXY"])
def test_invalid_sequences_rejected(seq):
    with pytest.raises(InvalidInputError, match="seq"):
        matrix_from_euler(seq, [0.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match="seq"):
        euler_from_matrix(seq, np.eye(3))


# --------------------------------------------------------------------------- axis-angle
@given(axes(), angles(-2 * np.pi, 2 * np.pi))
def test_rodrigues_forms_agree_and_match_scipy(n, theta):
    skew_form = matrix_from_axis_angle(n, theta, form="skew")
    outer_form = matrix_from_axis_angle(n, theta, form="outer")
    assert_close(skew_form, outer_form, atol=1e-14)
    assert_close(skew_form, Rotation.from_rotvec(theta * n).as_matrix(),
                 atol=1e-14)
    assert_close(matrix_from_axis_angle(3.7 * n, theta), skew_form, atol=1e-14)
    assert_close(skew_form @ n, n, atol=1e-14)      # the axis is fixed


def test_axis_angle_unknown_form_and_zero_axis():
    with pytest.raises(InvalidInputError, match="form"):
        matrix_from_axis_angle([0, 0, 1], 1.0, form="quaternion")
    with pytest.raises(InvalidInputError, match="non-zero"):
        matrix_from_axis_angle([0, 0, 0], 1.0)


@given(axes(), floats(0.1, np.pi - 0.1))
def test_axis_is_the_eigenvector_of_eigenvalue_one(n, theta):
    R = Rotation.from_rotvec(theta * n).as_matrix()
    axis, angle = axis_angle_from_matrix(R)
    w, V = np.linalg.eig(R)
    k = int(np.argmin(np.abs(w - 1.0)))
    assert abs(w[k] - 1.0) < 1e-9
    e = np.real(V[:, k])
    e /= np.linalg.norm(e)
    assert abs(abs(axis @ e) - 1.0) < 1e-9
    assert_close(axis, n, atol=1e-9)               # sign fixed by angle > 0
    assert angle == pytest.approx(theta, abs=1e-12)
    assert angle == pytest.approx(math.acos((np.trace(R) - 1) / 2), abs=1e-9)
    others = np.sort(np.abs(np.angle(np.delete(w, k))))          # e^{+- i theta}
    assert_close(others, [theta, theta], atol=1e-9)
    deg_axis, deg = axis_angle_from_matrix(R, degrees=True)
    assert deg == pytest.approx(np.rad2deg(theta))


def test_theta_zero():
    axis, angle = axis_angle_from_matrix(np.eye(3))
    assert angle == 0.0 and np.isfinite(axis).all()
    assert np.linalg.norm(axis) == pytest.approx(1.0)
    np.testing.assert_array_equal(rotvec_from_matrix(np.eye(3)), [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(matrix_from_rotvec([0.0, 0.0, 0.0]), np.eye(3))
    np.testing.assert_array_equal(quat_from_rotvec([0.0, 0.0, 0.0]), [0, 0, 0, 1])
    np.testing.assert_array_equal(matrix_from_axis_angle([1, 2, 3], 0.0), np.eye(3))


@given(axes(), floats(1e-12, 1e-4))
def test_tiny_rotation_vectors(n, theta):
    v = theta * n
    R = Rotation.from_rotvec(v).as_matrix()
    assert_close(matrix_from_rotvec(v), R, atol=1e-15)
    assert_close(quat_from_rotvec(v), Rotation.from_rotvec(v).as_quat(),
                 atol=1e-15)
    assert_close(rotvec_from_matrix(R), v, atol=1e-15)


def _pi_checks(R, n):
    axis, angle = axis_angle_from_matrix(R)
    assert angle == pytest.approx(np.pi, abs=1e-12)
    assert abs(abs(axis @ n) - 1.0) < 1e-12                      # +n or -n: same rotation
    assert_close(R @ axis, axis, atol=1e-12)
    assert_close(matrix_from_axis_angle(axis, angle), R, atol=1e-12)
    rv = rotvec_from_matrix(R)
    assert np.linalg.norm(rv) == pytest.approx(np.pi, abs=1e-12)
    assert_close(R @ rv, rv, atol=1e-11)
    assert_close(matrix_from_rotvec(rv), R, atol=1e-12)
    assert_close(Rotation.from_rotvec(rv).as_matrix(), R, atol=1e-12)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_theta_pi_about_basis_axes(axis):
    n = np.eye(3)[axis]
    R = 2 * np.outer(n, n) - np.eye(3)
    assert_close(R, ELEMENTARY["xyz"[axis]](np.pi), atol=1e-15)
    _pi_checks(R, n)


@given(axes())
def test_theta_pi_about_random_axes(n):
    _pi_checks(2 * np.outer(n, n) - np.eye(3), n)


@given(axes(), floats(1e-9, 1e-5))
def test_theta_just_below_pi_keeps_the_axis_sign(n, eps):
    theta = np.pi - eps
    axis, angle = axis_angle_from_matrix(matrix_from_axis_angle(n, theta))
    assert angle == pytest.approx(theta, abs=1e-9)
    assert_close(axis, n, atol=1e-8)


@given(rotvecs())
def test_rotvec_both_ways_match_scipy(v):
    R = Rotation.from_rotvec(v)
    assert_close(matrix_from_rotvec(v), R.as_matrix(), atol=1e-14)
    assert_same_quat(quat_from_rotvec(v), R.as_quat(), atol=1e-14)
    back = rotvec_from_matrix(R.as_matrix())
    assert np.linalg.norm(back) <= np.pi + 1e-12
    assert_close(matrix_from_rotvec(back), R.as_matrix(), atol=1e-12)
    if np.linalg.norm(v) < np.pi - 1e-6:                           # unique below pi
        assert_close(back, R.as_rotvec(), atol=1e-9)
        assert_close(rotvec_from_quat(R.as_quat()), v, atol=1e-9)
    assert_close(matrix_from_rotvec(np.rad2deg(v), degrees=True), R.as_matrix(),
                 atol=1e-12)


@given(unit_quaternions())
def test_rotvec_from_quat_scalar_first_and_double_cover(q):
    a = rotvec_from_quat(q)
    assert_close(rotvec_from_quat(q[[3, 0, 1, 2]], scalar_first=True), a, atol=0)
    assert_close(matrix_from_rotvec(rotvec_from_quat(-q)),
                 matrix_from_rotvec(a), atol=1e-12)


# --------------------------------------------------------------------------- nearest_rotation
@given(rotation_matrices(), vectors(9), floats(1e-6, 1e-2), rotation_matrices())
def test_nearest_rotation_of_noisy_matrix(R, noise, eps, Q):
    M = R + eps * noise.reshape(3, 3)
    N = nearest_rotation(M)
    assert_rotation(N, atol=1e-12)
    dist = np.linalg.norm(M - R)
    assert np.linalg.norm(N - R) <= 2 * dist + 1e-12               # triangle + optimality
    assert np.linalg.norm(M - N) <= np.linalg.norm(M - Q) + 1e-12   # closest of all rotations
    assert is_rotation(N)


@given(rotation_matrices(), st.sampled_from([np.diag([1.0, 1, -1]), -np.eye(3)]))
def test_nearest_rotation_of_reflection_is_proper(R, flip):
    N = nearest_rotation(R @ flip)
    assert_rotation(N, atol=1e-12)


def test_nearest_rotation_fixed_points_and_batches():
    R = rot_z(0.3) @ rot_x(1.1)
    assert_close(nearest_rotation(R), R, atol=1e-14)
    assert_close(nearest_rotation(3.0 * R), R, atol=1e-14)
    batch = np.stack([R, np.diag([1.0, 1.0, -1.0]), 2 * np.eye(3)])
    out = nearest_rotation(batch)
    assert out.shape == (3, 3, 3)
    assert_rotation(out, atol=1e-12)
    assert_close(out[2], np.eye(3), atol=1e-14)


# --------------------------------------------------------------------------- validation
def test_check_rotation_names_the_residual():
    with pytest.raises(InvalidTransformError, match=r"determinant -1 \(a reflection\)"):
        check_rotation(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InvalidTransformError, match=r"orthonormal.*R\^T R - I"):
        check_rotation(np.diag([2.0, 1.0, 1.0]))
    with pytest.raises(InvalidTransformError, match="^pose "):
        check_rotation(2 * np.eye(3), name="pose")
    with pytest.raises(InvalidTransformError, match=r"at index \(1,\)"):
        check_rotation(np.stack([np.eye(3), np.diag([1.0, -1.0, -1.0]) * 1.5]))
    batch = Rotation.random(20_000, rng=5).as_matrix()      # crosses the block size
    check_rotation(batch)
    batch[12_345] = batch[12_345] @ np.diag([1.0, 1.0, -1.0])
    with pytest.raises(InvalidTransformError, match=r"determinant -1.*at index \(12345,\)"):
        check_rotation(batch)
    assert is_rotation(np.eye(3) + 1e-8)
    assert not is_rotation(np.eye(3) + 1e-4)
    assert is_rotation(np.eye(3) + 1e-4, atol=1e-3)
    assert not is_rotation(np.diag([1.0, -1.0, 1.0]))


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_inputs_name_the_argument(bad):
    R = np.eye(3)
    R[1, 2] = bad
    for f in (axis_angle_from_matrix, rotvec_from_matrix, rpy_from_matrix, check_rotation,
              nearest_rotation):
        with pytest.raises(ValueError, match="must contain only finite"):
            f(R)
    with pytest.raises(ValueError, match="matrix"):
        euler_from_matrix("xyz", R)
    with pytest.raises(ValueError, match="angles"):
        matrix_from_euler("xyz", [0.0, bad, 0.0])
    with pytest.raises(ValueError, match="rpy"):
        matrix_from_rpy([bad, 0.0, 0.0])
    with pytest.raises(ValueError, match="angle"):
        rot_x(bad)
    with pytest.raises(ValueError, match="angle"):
        matrix_from_axis_angle([0, 0, 1], bad)
    with pytest.raises(ValueError, match="axis"):
        matrix_from_axis_angle([0, bad, 1], 0.5)
    with pytest.raises(ValueError, match="rotvec"):
        matrix_from_rotvec([0.0, 0.0, bad])
    with pytest.raises(ValueError, match=r"\bq\b"):
        euler_from_quat("xyz", [0.0, 0.0, bad, 1.0])
    with pytest.raises(ValueError, match="theta"):
        rot2d(bad)
    with pytest.raises(ValueError, match="translation"):
        translation2d(bad, 0.0)


def test_zero_quaternion_is_rejected_not_nan():
    with pytest.raises(InvalidInputError, match="zero quaternion"):
        euler_from_quat("xyz", [0.0, 0.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match="zero quaternion"):
        rotvec_from_quat([0.0, 0.0, 0.0, 0.0])


def test_wrong_shapes_name_the_expected_shape():
    with pytest.raises(InvalidInputError, match=r"\(\.\.\., 3\)"):
        matrix_from_euler("xyz", [0.0, 0.0])
    with pytest.raises(InvalidInputError, match=r"\(\.\.\., 3\)"):
        matrix_from_rpy([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match=r"\(\.\.\., 3, 3\)"):
        euler_from_matrix("xyz", np.eye(4))
    with pytest.raises(InvalidInputError, match=r"\(\.\.\., 3, 3\)"):
        axis_angle_from_matrix(np.eye(2))
    with pytest.raises(InvalidInputError, match=r"\(\.\.\., 3\)"):
        matrix_from_rotvec([1.0, 2.0])
    with pytest.raises(InvalidInputError, match=r"\(\.\.\., 4\)"):
        euler_from_quat("xyz", [0.0, 0.0, 1.0])


# --------------------------------------------------------------------------- 2D
@given(angles(), angles())
def test_rot2d(a, b):
    c, s = math.cos(a), math.sin(a)
    np.testing.assert_array_equal(rot2d(a), [[c, -s], [s, c]])
    R = rot2d(a)
    assert_close(R.T @ R, np.eye(2), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert_close(rot2d(a) @ rot2d(b), rot2d(a + b), atol=1e-14)
    assert_close(rot2d(np.rad2deg(a), degrees=True), R, atol=1e-15)
    H = rot2d_homogeneous(a)
    np.testing.assert_array_equal(H[:2, :2], R)
    np.testing.assert_array_equal(H[2], [0, 0, 1])
    np.testing.assert_array_equal(H[:2, 2], [0, 0])
    # the 2D rotation is the z rotation restricted to the plane
    assert_close(rot_z(a)[:2, :2], R, atol=0)


def test_rot2d_pinned_and_batched():
    assert_close(rot2d(90, degrees=True) @ [1.0, 0.0], [0.0, 1.0], atol=1e-15)
    assert_close(rot2d(np.pi) @ [1.0, 2.0], [-1.0, -2.0], atol=1e-15)
    assert rot2d([0.1, 0.2, 0.3]).shape == (3, 2, 2)
    assert rot2d_homogeneous([0.1, 0.2]).shape == (2, 3, 3)
    np.testing.assert_array_equal(translation2d(2.0, -3.0), [[1, 0, 2], [0, 1, -3], [0, 0, 1]])


def test_rpy_and_quaternion_both_ways_match_scipy():
    rng = np.random.default_rng(3)
    rpy = rng.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(50, 3))
    expected = Rotation.from_euler("xyz", rpy).as_quat()
    q = fg.quat_from_rpy(rpy)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", q, expected)), 1.0, atol=1e-12)
    assert (q[:, 3] >= 0).all()
    np.testing.assert_allclose(fg.rpy_from_quat(q), rpy, atol=1e-9)
    np.testing.assert_allclose(fg.quat_from_rpy(np.rad2deg(rpy), degrees=True), q, atol=1e-12)


def test_a_rotation_vector_whose_norm_overflows_is_refused_not_nan():
    with pytest.raises(fg.InvalidInputError, match="rotvec is too large"):
        fg.Transform.from_rotvec([1e308, 1e308, 0.0])
    with pytest.raises(fg.InvalidInputError, match="rotvec is too large"):
        fg.matrix_from_rotvec([1e308, 1e308, 0.0])
