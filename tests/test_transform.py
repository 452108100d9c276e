"""The Transform value type: kinds, composition, inverses, actions on points and planes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from strategies import (
    affine_matrices,
    assert_close,
    assert_rotation,
    assert_same_quat,
    floats,
    invertible_transforms,
    point_batches,
    points,
    projective_transforms,
    rigid_transforms,
    rotation_matrices,
    scales,
    similarity_transforms,
    translations,
    unit_quaternions,
    vectors,
)

import framegraph as fg
from framegraph import (
    InvalidInputError,
    InvalidTransformError,
    NotInvertibleError,
    Quaternion,
    Transform,
    TransformKind,
    rot_x,
    rot_y,
    rot_z,
)
from framegraph.wire import as_points_array, ros_stamp

K = TransformKind
ANY_KIND = st.one_of(invertible_transforms(), st.just(Transform.from_intrinsics(500, 400, 320,
                                                                                 240)))


def hmat(A, t=(0.0, 0.0, 0.0)):
    m = np.eye(4)
    m[:3, :3] = A
    m[:3, 3] = t
    return m


def apply_reference(m, p):
    """Points through a 4x4 matrix the long way: homogeneous column, multiply, divide."""
    ph = np.concatenate([p, np.ones((len(p), 1))], axis=1)
    out = (m @ ph.T).T
    return out[:, :3] / out[:, 3:]


def assert_identity(T, atol=1e-9):
    assert_close(T.matrix, np.eye(4), atol=atol)


# --------------------------------------------------------------------------- kind inference
def test_kind_inference_pinned():
    assert Transform.identity().kind is K.RIGID
    assert Transform(np.eye(4)).kind is K.RIGID
    assert Transform(hmat(rot_z(0.3), [1, 2, 3])).kind is K.RIGID
    assert Transform(hmat(2.5 * rot_x(1.0), [1, 0, 0])).kind is K.SIMILARITY
    assert Transform.from_scale(2.0).kind is K.SIMILARITY                   # uniform
    assert Transform.from_scale(2.0, 3.0, 4.0).kind is K.AFFINE             # notes section J
    assert Transform.from_scale(-1.0, 1.0, 1.0).kind is K.AFFINE            # reflection
    assert Transform(np.diag([1.0, 1.0, -1.0, 1.0])).kind is K.AFFINE
    assert Transform(-np.eye(4) * [1, 1, 1, -1]).kind is K.AFFINE           # point reflection
    shear = np.eye(4)
    shear[0, 1] = 0.5
    assert Transform(shear).kind is K.AFFINE
    proj = np.eye(4)
    proj[3, 2] = 0.1
    assert Transform(proj).kind is K.PROJECTIVE
    assert Transform(np.hstack([np.eye(3), np.zeros((3, 1))])).kind is K.PROJECTION


@given(rotation_matrices(), translations(), scales())
def test_inference_of_rigid_and_similarity(R, t, s):
    assert Transform(hmat(R, t)).kind is K.RIGID
    assume(abs(s - 1.0) > 1e-3)
    T = Transform(hmat(s * R, t))
    assert T.kind is K.SIMILARITY
    assert T.scale == pytest.approx(s, rel=1e-12)
    assert_close(T.rotation, R, atol=1e-12)
    np.testing.assert_array_equal(T.translation, t)


@given(affine_matrices(), translations())
def test_inference_of_affine(A, t):
    sv = np.linalg.svd(A, compute_uv=False)
    assume(np.linalg.det(A) < 0 or sv[0] - sv[2] > 1e-3)   # not a similarity
    assert Transform(hmat(A, t)).kind is K.AFFINE


@given(projective_transforms())
def test_inference_of_projective(T):
    assert Transform(T.matrix).kind is K.PROJECTIVE


# --------------------------------------------------------------------------- declared kinds
def test_declared_rigid_is_verified():
    with pytest.raises(InvalidTransformError, match=r"R\^T R - I.*det R = 8") as e:
        Transform(np.diag([2.0, 2.0, 2.0, 1.0]), kind="rigid")
    assert e.value.details["determinant"] == pytest.approx(8.0)
    assert e.value.details["residual"] == pytest.approx(3.0)
    with pytest.raises(InvalidTransformError, match=r"determinant -1 \(a reflection\)") as e:
        Transform(np.diag([1.0, 1.0, -1.0, 1.0]), kind="rigid")
    assert e.value.details["determinant"] == pytest.approx(-1.0)
    noisy = hmat(rot_z(0.2) + 1e-4)
    with pytest.raises(InvalidTransformError, match="nearest_rotation"):
        Transform(noisy, "rigid")
    assert Transform(noisy, "rigid", atol=1e-3).kind is K.RIGID


def test_declared_other_kinds_are_verified():
    with pytest.raises(InvalidTransformError, match=r"A\^T A / s\^2 - I"):
        Transform.from_matrix(np.diag([1.0, 2.0, 3.0, 1.0]), "similarity")
    with pytest.raises(InvalidTransformError, match="singular"):
        Transform(np.diag([0.0, 0.0, 0.0, 1.0]), "similarity")
    proj = np.eye(4)
    proj[3, 0] = 0.5
    with pytest.raises(InvalidTransformError, match="last row"):
        Transform(proj, "affine")
    with pytest.raises(InvalidTransformError, match="3x4"):
        Transform(np.eye(4), "projection")
    with pytest.raises(InvalidTransformError, match="4x4"):
        Transform(np.zeros((3, 4)), "rigid")
    with pytest.raises(InvalidTransformError, match="kind must be one of"):
        Transform(np.eye(4), "euclidean")
    # a more general declaration of a specific matrix is accepted and kept
    assert Transform(np.eye(4), "affine").kind is K.AFFINE
    assert Transform(np.eye(4), K.PROJECTIVE).kind is K.PROJECTIVE
    assert Transform(np.eye(4), "RIGID").kind is K.RIGID


def test_constructor_scale_and_declared_kind():
    assert Transform.from_rpy([0.1, 0.2, 0.3], scale=2.0).kind is K.SIMILARITY
    assert Transform.from_rpy([0.1, 0.2, 0.3], kind="affine").kind is K.AFFINE
    with pytest.raises(InvalidTransformError, match="scale"):
        Transform.from_rpy([0.1, 0.2, 0.3], scale=2.0, kind="rigid")
    with pytest.raises(InvalidTransformError, match="projection"):
        Transform.from_rpy([0.1, 0.2, 0.3], kind="projection")
    with pytest.raises(InvalidInputError, match="scale must be > 0"):
        Transform.from_rpy([0.1, 0.2, 0.3], scale=-1.0)


# --------------------------------------------------------------------------- composition
@given(ANY_KIND, invertible_transforms())
def test_composition_kind_is_the_most_general(A, B):
    C = A @ B
    assert C.kind is max(A.kind, B.kind, key=lambda k: k.rank)
    assert_close(C.matrix, A.matrix @ B.matrix, atol=0)


def test_projection_composition_rules():
    P = Transform.from_intrinsics(500, 500, 320, 240)
    T = Transform.from_rpy([0.1, -0.2, 0.3], [0.5, 0.0, 2.0])
    assert (P @ T).kind is K.PROJECTION
    assert (P @ Transform.from_scale(1, 2, 3)).matrix.shape == (3, 4)
    with pytest.raises(InvalidTransformError, match="projection"):
        T @ P
    with pytest.raises(InvalidTransformError, match="projection"):
        P @ P
    with pytest.raises(TypeError):
        T @ np.eye(4)
    with pytest.raises(TypeError):
        np.eye(4) @ T


@given(invertible_transforms(), invertible_transforms(), invertible_transforms())
def test_composition_is_associative(A, B, C):
    assert_close(((A @ B) @ C).matrix, (A @ (B @ C)).matrix, rtol=1e-12,
                 atol=1e-9)


@given(invertible_transforms(), invertible_transforms(), point_batches())
def test_composition_applies_right_to_left(A, B, p):
    assume(np.all(np.abs((A @ B).apply(np.hstack([p, np.ones((len(p), 1))]))[:, 3]) > 1e-3))
    assume(np.all(np.abs(B.apply(np.hstack([p, np.ones((len(p), 1))]))[:, 3]) > 1e-3))
    assert_close((A @ B).apply(p), A.apply(B.apply(p)), rtol=1e-8, atol=1e-6)


# --------------------------------------------------------------------------- inverses
@given(invertible_transforms())
def test_transform_times_inverse_is_identity(T):
    inv = T.inverse()
    assert inv.kind is T.kind
    assert T.is_invertible
    assert_identity(T @ inv)
    assert_identity(inv @ T)
    assert_close(inv.matrix, np.linalg.inv(T.matrix), rtol=1e-9, atol=1e-9)


@given(rigid_transforms())
def test_rigid_inverse_is_the_notes_closed_form(T):
    R, t = T.matrix[:3, :3], T.matrix[:3, 3]
    assert_close(T.inverse().matrix, hmat(R.T, -R.T @ t), atol=1e-15)
    assert_rotation(T.inverse().rotation, atol=1e-12)


@given(similarity_transforms(), point_batches())
def test_similarity_inverse_maps_points_back(T, p):
    assert_close(T.inverse().apply(T.apply(p)), p, atol=1e-9)
    assert T.inverse().scale == pytest.approx(1.0 / T.scale, rel=1e-12)


def test_projection_has_no_inverse():
    P = Transform.from_intrinsics(500, 500, 320, 240)
    with pytest.raises(NotInvertibleError, match="projection has no inverse"):
        P.inverse()
    assert not P.is_invertible
    with pytest.raises(NotInvertibleError):
        Transform(np.hstack([rot_z(0.4), np.ones((3, 1))])).inverse()


@pytest.mark.parametrize("eps", [1e-13, 1e-15, 0.0])
def test_near_singular_affine_inverse_refused(eps):
    T = Transform(np.diag([1.0, 1.0, eps, 1.0]))
    assert T.kind is K.AFFINE
    with pytest.raises(NotInvertibleError, match="condition number"):
        T.inverse()
    assert not T.is_invertible


def test_singular_projective_inverse_refused():
    m = np.ones((4, 4))
    m[0, 0] = 2.0
    with pytest.raises(NotInvertibleError, match="condition number"):
        Transform(m).inverse()


def test_well_conditioned_affine_inverse_accepted():
    T = Transform(np.diag([1.0, 1.0, 1e-6, 1.0]))
    assert_identity(T @ T.inverse())


def test_notes_worked_example():
    # notes F-3: ^A T = T(0, ty, tz) Rx(90) Ry(90) Rz(90) (post-multiplied). By hand,
    # Rx(90) Ry(90) Rz(90) = [[0, 0, 1], [0, -1, 0], [1, 0, 0]] (pi about (x + z)/sqrt 2)
    ty, tz = 2.0, 3.0
    T = (Transform.from_translation([0.0, ty, tz])
         @ Transform.from_axis_angle([1, 0, 0], 90, degrees=True)
         @ Transform.from_rotation_matrix(rot_y(90, degrees=True))
         @ Transform.from_rpy([0, 0, 90], degrees=True))
    expected = np.array([[0, 0, 1, 0], [0, -1, 0, ty], [1, 0, 0, tz], [0, 0, 0, 1.0]])
    assert T.kind is K.RIGID
    assert_close(T.matrix, expected, atol=1e-15)
    # ^E N = Rz^-1 Ry^-1 Rx^-1 T^-1 ^A N; by hand [R^T, -R^T t] = [[0,0,1,-tz],[0,-1,0,ty],...]
    inv_expected = np.array([[0, 0, 1, -tz], [0, -1, 0, ty], [1, 0, 0, 0], [0, 0, 0, 1.0]])
    assert_close(T.inverse().matrix, inv_expected, atol=1e-15)
    chain = (Transform.from_rotation_matrix(rot_z(-90, degrees=True))
             @ Transform.from_rotation_matrix(rot_y(-90, degrees=True))
             @ Transform.from_rotation_matrix(rot_x(-90, degrees=True))
             @ Transform.from_translation([0.0, -ty, -tz]))
    assert_close(chain.matrix, inv_expected, atol=1e-15)
    assert_close(T.apply([1.0, 0.0, 0.0]), [0.0, ty, tz + 1.0], atol=1e-15)
    assert_close(T.inverse().apply([0.0, ty, tz + 1.0]), [1, 0, 0], atol=1e-15)


# --------------------------------------------------------------------------- actions
@given(invertible_transforms(), point_batches())
def test_apply_is_homogeneous_matrix_multiplication(T, p):
    h = np.hstack([p, np.ones((len(p), 1))]) @ T.matrix[3]
    assume(np.all(np.abs(h) > 1e-3))
    assert_close(T.apply(p), apply_reference(T.matrix, p), rtol=1e-10,
                 atol=1e-9)
    ph = np.hstack([p, np.ones((len(p), 1))])
    assert_close(T.apply(ph), ph @ T.matrix.T, rtol=1e-12, atol=1e-12)
    assert_close(T.apply(p[0]), T.apply(p)[0], atol=1e-12, rtol=1e-12)
    assert T.apply(p[0]).shape == (3,)


def test_apply_vectors_needs_a_spatial_transform():
    proj = np.eye(4)
    proj[3, 2] = 0.1
    with pytest.raises(InvalidTransformError, match="apply_vectors"):
        Transform(proj).apply_vectors([1.0, 0.0, 0.0])


@given(rigid_transforms(), points(), points(), points())
def test_rigid_preserves_distances_and_angles(T, a, b, c):
    A, B, C = T.apply(np.stack([a, b, c]))
    assert np.linalg.norm(A - B) == pytest.approx(np.linalg.norm(a - b), abs=1e-9)
    assert np.linalg.norm(A - C) == pytest.approx(np.linalg.norm(a - c), abs=1e-9)
    # angle at a: compare dot products (equal lengths and equal dots means equal angles)
    assert abs((B - A) @ (C - A) - (b - a) @ (c - a)) <= 1e-8
    u, v = T.apply_vectors(np.stack([b - a, c - a]))
    assert_close(np.cross(u, v), T.rotation @ np.cross(b - a, c - a), atol=1e-8)


@given(similarity_transforms(), points(), points(), points())
def test_similarity_scales_distances_and_keeps_angles(T, a, b, c):
    A, B, C = T.apply(np.stack([a, b, c]))
    s = T.scale
    assert np.linalg.norm(A - B) == pytest.approx(s * np.linalg.norm(a - b), rel=1e-9,
                                                  abs=1e-9)
    dots = (B - A) @ (C - A), s * s * ((b - a) @ (c - a))
    assert abs(dots[0] - dots[1]) <= 1e-7 + 1e-9 * abs(dots[1])


def test_non_uniform_scaling_changes_angles():
    T = Transform.from_scale(1.0, 3.0, 1.0)
    u, v = T.apply_vectors([[1.0, 1.0, 0.0], [1.0, -1.0, 0.0]])
    assert u @ v == pytest.approx(-8.0)            # was orthogonal, is not any more


# --------------------------------------------------------------------------- value semantics
def test_immutability():
    m = hmat(rot_z(0.3), [1.0, 2.0, 3.0])
    T = Transform(m)
    m[0, 3] = 99.0
    assert T.matrix[0, 3] == 1.0
    with pytest.raises(ValueError):
        T.matrix[0, 3] = 5.0
    assert not T.matrix.flags.writeable
    t = T.translation
    t[0] = 7.0
    assert T.translation[0] == 1.0
    with pytest.raises(AttributeError):
        T.kind = K.AFFINE
    assert Transform(T) == T


@given(ANY_KIND)
def test_dict_round_trip_is_exact(T):
    d = T.to_dict()
    back = Transform.from_dict(json.loads(json.dumps(d)))
    assert back == T
    assert back.kind is T.kind
    assert back.matrix.tobytes() == T.matrix.tobytes()
    assert hash(back) == hash(T)


def test_from_dict_needs_a_matrix():
    with pytest.raises(InvalidTransformError, match="'matrix'"):
        Transform.from_dict({"kind": "rigid"})
    with pytest.raises(InvalidTransformError):
        Transform.from_dict({"matrix": np.diag([2.0, 2, 2, 1]).tolist(), "kind": "rigid"})


# --------------------------------------------------------------------------- constructors
@given(unit_quaternions(), translations(), floats(-9e-4, 9e-4))
def test_from_quaternion_normalises_within_tolerance(q, t, eps):
    T = Transform.from_quaternion(q * (1.0 + eps), t)
    assert T.kind is K.RIGID
    assert_rotation(T.rotation, atol=1e-12)
    assert_close(T.rotation, Rotation.from_quat(q).as_matrix(), atol=1e-12)
    np.testing.assert_array_equal(T.translation, t)
    assert_same_quat(T.as_quaternion(), q, atol=1e-12)
    assert T.as_quaternion()[3] >= 0
    assert_close(T.as_quaternion(scalar_first=True), T.as_quaternion()[[3, 0, 1, 2]])
    assert_close(Transform.from_quaternion(q[[3, 0, 1, 2]], t, scalar_first=True)
                 .matrix, Transform.from_quaternion(q, t).matrix, atol=0)
    assert T.quaternion().isclose(Quaternion(*q), atol=1e-12)


@pytest.mark.parametrize("factor", [1.0011, 0.9989, 2.0, 0.5])
def test_from_quaternion_rejects_off_unit(factor):
    q = np.array([0.1, 0.2, 0.3, 0.9])
    q /= np.linalg.norm(q)
    with pytest.raises(InvalidInputError, match="unit norm within 0.001"):
        Transform.from_quaternion(q * factor)
    with pytest.raises(InvalidInputError, match="unit norm"):
        Transform.from_quaternion(Quaternion(*(q * factor)))


@pytest.mark.filterwarnings("ignore::framegraph.GimbalLockWarning")
@given(rotation_matrices(), translations())
def test_rotation_readers_round_trip(R, t):
    # (exactness of Euler angles, incl. within the lock threshold, is in test_rotations)
    T = Transform.from_rotation_matrix(R, t)
    assert_close(Transform.from_rpy(T.as_rpy(), t).matrix, T.matrix, atol=1e-6)
    assert_close(Transform.from_euler("ZXZ", T.as_euler("ZXZ"), t).matrix,
                 T.matrix, atol=1e-6)
    assert_close(Transform.from_rotvec(T.as_rotvec(), t).matrix, T.matrix,
                 atol=1e-12)
    assert_close(T.as_rotvec(), Rotation.from_matrix(R).as_rotvec(), atol=1e-6)


def test_readers_need_the_right_kind():
    A = Transform.from_scale(1.0, 2.0, 3.0)
    for reader in ("rotation", "scale"):
        with pytest.raises(InvalidTransformError, match=reader):
            getattr(A, reader)
    np.testing.assert_array_equal(A.translation, [0, 0, 0])
    with pytest.raises(InvalidTransformError, match="translation"):
        _ = Transform.from_intrinsics(1, 1, 0, 0).translation
    assert Transform.identity().scale == 1.0


def test_from_rotation_matrix_validates():
    with pytest.raises(InvalidTransformError, match="reflection"):
        Transform.from_rotation_matrix(np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(InvalidTransformError, match="rotation"):
        Transform.from_rotation_matrix(np.stack([np.eye(3)] * 2))


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", [(0, 0), (2, 3), (3, 3)])
def test_non_finite_matrix_rejected(bad, where):
    m = np.eye(4)
    m[where] = bad
    with pytest.raises(InvalidTransformError, match=rf"matrix.*finite.*index \({where[0]}, "):
        Transform(m)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_arguments_name_the_argument(bad):
    T = Transform.identity()
    cases = [
        ("translation", lambda: Transform.from_rpy([0, 0, 0], [0.0, bad, 0.0])),
        ("translation", lambda: Transform.from_translation([bad, 0.0, 0.0])),
        ("rpy", lambda: Transform.from_rpy([0.0, 0.0, bad])),
        ("angles", lambda: Transform.from_euler("xyz", [bad, 0.0, 0.0])),
        ("angle", lambda: Transform.from_axis_angle([0, 0, 1], bad)),
        ("axis", lambda: Transform.from_axis_angle([0, bad, 1], 0.1)),
        ("rotvec", lambda: Transform.from_rotvec([0.0, bad, 0.0])),
        ("quaternion", lambda: Transform.from_quaternion([0.0, 0.0, bad, 1.0])),
        ("rotation", lambda: Transform.from_rotation_matrix(np.full((3, 3), bad))),
        ("scale", lambda: Transform.from_rpy([0, 0, 0], scale=bad)),
        ("scale", lambda: Transform.from_scale(bad)),
        ("fx", lambda: Transform.from_intrinsics(bad, 1, 0, 0)),
        ("points", lambda: T.apply([[0.0, bad, 0.0]])),
        ("points", lambda: T.apply([0.0, 0.0, 0.0, bad])),
        ("vectors", lambda: T.apply_vectors([[bad, 0.0, 0.0]])),
        ("planes", lambda: T.apply_planes([[0.0, 0.0, 1.0, bad]])),
    ]
    for name, call in cases:
        with pytest.raises(ValueError, match=name):
            call()


def test_wrong_shapes_name_the_expected_shape():
    T = Transform.identity()
    with pytest.raises(InvalidTransformError, match=r"\(4, 4\).*\(3, 4\).*got shape \(3, 3\)"):
        Transform(np.eye(3))
    with pytest.raises(InvalidTransformError, match="numeric"):
        Transform("identity")
    with pytest.raises(InvalidInputError, match=r"\(N, 3\) or \(N, 4\).*got shape \(2, 2\)"):
        T.apply(np.zeros((2, 2)))
    with pytest.raises(InvalidInputError, match=r"\(N, 3\)"):
        T.apply(np.zeros((2, 3, 3)))
    with pytest.raises(InvalidInputError, match=r"\(N, 4\)"):
        T.apply_planes(np.zeros((2, 3)))
    with pytest.raises(InvalidInputError, match=r"\(N, 3\)"):
        T.apply_vectors(np.zeros((2, 4)))
    with pytest.raises(InvalidInputError, match=r"\(\.\.\., 3\)"):
        Transform.from_translation([1.0, 2.0])
    with pytest.raises(InvalidInputError, match=r"\(3,\)"):
        Transform.from_rpy([1.0, 2.0])
    with pytest.raises(InvalidInputError, match=r"\(4,\)"):
        Transform.from_quaternion([0.0, 0.0, 1.0])
    with pytest.raises(InvalidInputError, match="isclose"):
        T.isclose(np.eye(4))


@pytest.mark.parametrize("T", [Transform.identity(), Transform.from_scale(2.0),
                               Transform.from_scale(1, 2, 3),
                               Transform(np.eye(4) + np.eye(4)[::-1] * 0.1)],
                         ids=["rigid", "similarity", "affine", "projective"])
def test_empty_batches(T):
    assert T.apply(np.zeros((0, 3))).shape == (0, 3)
    assert T.apply(np.zeros((0, 4))).shape == (0, 4)
    assert T.apply_planes(np.zeros((0, 4))).shape == (0, 4)
    if T.kind is not K.PROJECTIVE:
        assert T.apply_vectors(np.zeros((0, 3))).shape == (0, 3)
    P = Transform.from_intrinsics(1, 1, 0, 0) @ T
    pix, depth = P.project(np.zeros((0, 3)))
    assert pix.shape == (0, 2) and depth.shape == (0,)


def test_isclose_and_repr():
    a = Transform.from_rpy([0.1, 0.2, 0.3])
    b = Transform(a.matrix + 1e-9)
    assert a.isclose(b) and not a.isclose(b, atol=1e-12)
    assert not a.isclose(Transform.from_intrinsics(1, 1, 0, 0))
    assert a != Transform(a.matrix, "affine")          # equality includes the kind
    assert "kind='rigid'" in repr(a)
    assert str(K.RIGID) == "rigid" and K.PROJECTION.rank > K.AFFINE.rank


@given(vectors(3, 0.2, 5.0))
def test_from_scale_matches_notes_section_j(s):
    T = Transform.from_scale(*s)
    np.testing.assert_array_equal(T.matrix, np.diag([*s, 1.0]))
    assert_close(T.apply([1.0, 1.0, 1.0]), s, atol=0)


def test_perspective_flag_is_scale_free():
    assert Transform.from_intrinsics(1e-5, 1e-5, 0.0, 0.0).is_perspective
    assert not Transform(np.zeros((3, 4))).is_perspective
    assert not Transform.identity().is_perspective


# --------------------------------------------------------------------------- rigid stays rigid
def _orth_error(T) -> float:
    R = T.matrix[:3, :3]
    return float(np.max(np.abs(R.T @ R - np.eye(3))))


def test_the_doubling_chain_of_the_issue_stays_orthonormal():
    # T = T @ R @ T fifty times: without renormalisation max|R^T R - I| reaches 0.05
    T = Transform.from_rpy([0.3, -0.2, 1.1], translation=[0.01, -0.02, 0.005])
    R = Transform.from_rpy([0.1, 0.7, -0.4])
    for _ in range(50):
        T = T @ R @ T
        assert T.kind is K.RIGID
        assert _orth_error(T) <= 1e-12
        Ti = T.inverse()
        assert _orth_error(Ti) <= 1e-12
        # the closed-form inverse is the inverse: rotation to rounding, translation to
        # rounding relative to its size (it doubles each step)
        P = (T @ Ti).matrix
        assert np.abs(P[:3, :3] - np.eye(3)).max() <= 1e-12
        assert np.abs(P[:3, 3]).max() <= 1e-12 * max(1.0, np.abs(T.matrix[:3, 3]).max())


_STEP = st.sampled_from(["right", "left", "inverse", "double"])


@given(st.lists(st.tuples(_STEP, unit_quaternions(), translations(1.0)), min_size=20,
                max_size=300))
def test_long_chains_of_rigid_products_and_inverses_stay_orthonormal(steps):
    T = Transform.identity()
    for op, q, t in steps:
        X = Transform.from_quaternion(q, t)
        if op == "right":
            T = T @ X
        elif op == "left":
            T = X @ T
        elif op == "inverse":
            T = T.inverse()
        else:
            T = T @ X @ T
        assert T.kind is K.RIGID
        assert _orth_error(T) <= 1e-12
        assert abs(np.linalg.det(T.matrix[:3, :3]) - 1.0) <= 1e-12


@given(st.lists(st.tuples(st.sampled_from(["right", "left", "inverse"]), unit_quaternions(),
                          translations(1.0)), min_size=20, max_size=300))
def test_long_rigid_chains_match_scipy_to_rounding(steps):
    # the same chain through scipy's Rotation (quaternion products) and a translation
    T = Transform.identity()
    rot, trans = Rotation.identity(), np.zeros(3)
    for op, q, t in steps:
        X = Transform.from_quaternion(q, t)
        rx = Rotation.from_quat(q)
        if op == "right":  # (R, t) (Rx, tx) = (R Rx, R tx + t)
            T, rot, trans = T @ X, rot * rx, rot.apply(t) + trans
        elif op == "left":
            T, rot, trans = X @ T, rx * rot, rx.apply(trans) + t
        else:
            T, rot, trans = T.inverse(), rot.inv(), -rot.inv().apply(trans)
    n = len(steps)
    assert_close(T.matrix[:3, :3], rot.as_matrix(), atol=n * 1e-14)
    assert_close(T.matrix[:3, 3], trans, atol=n * 1e-14)


def test_a_noisy_rigid_input_gives_an_orthonormal_product_and_inverse():
    # a calibration edge accepted as rigid (within 1e-6) but off orthonormal by ~1e-7
    m = np.eye(4)
    m[:3, :3] = rot_z(0.4) + 1e-7 * np.array([[0.3, -0.2, 0.5], [0.1, 0.4, -0.3],
                                               [-0.6, 0.2, 0.1]])
    m[:3, 3] = [1.0, 2.0, 3.0]
    T = Transform(m)
    assert T.kind is K.RIGID and _orth_error(T) > 1e-8
    assert T.matrix is T.matrix and np.array_equal(T.matrix, m)  # the input is kept as given
    for U in (T.inverse(), T @ Transform.identity(), Transform.identity() @ T, T @ T):
        assert U.kind is K.RIGID
        assert _orth_error(U) <= 1e-12
    # and within the input's own error of the exact inverse of what was given
    assert_close(T.inverse().matrix, np.linalg.inv(m), atol=1e-6)
    assert _orth_error(T._orthonormal()) <= 1e-12


def test_renormalisation_keeps_a_clean_product_unchanged():
    A = Transform.from_rpy([0.3, -0.2, 1.1], translation=[1, 2, 3])
    B = Transform.from_rpy([-0.5, 0.4, 0.2], translation=[-1, 0, 2])
    assert np.array_equal((A @ B).matrix, A.matrix @ B.matrix)  # few products: no rewrite
    assert A._orthonormal() is A


# --------------------------------------------------------------------------- apply's one pass
@given(invertible_transforms(), point_batches(bound=1e3, max_rows=40))
def test_the_one_pass_apply_matches_the_numpy_kernel(T, p):
    from framegraph import _kernels

    out, finite = _kernels.apply_affine(T.matrix, p)
    ref = _kernels.apply_affine_numpy(T.matrix, p)
    assert out.shape == p.shape and finite in (True, None)
    scale = 1.0 + np.abs(T.matrix).max() * (1.0 + np.abs(p).max())
    assert np.abs(out - ref).max(initial=0.0) <= 1e-13 * scale
    if T.kind is not K.PROJECTIVE:
        assert_close(T.apply(p), ref, atol=1e-13 * scale)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("n", [1, 7, 5000])
def test_apply_names_a_non_finite_point_found_in_the_same_pass(bad, n):
    from framegraph import _kernels

    p = np.random.default_rng(n).normal(size=(n, 3))
    k = n // 2
    p[k, 2] = bad
    T = Transform.from_rpy([0.1, 0.2, 0.3], translation=[1, 2, 3])
    with pytest.raises(InvalidInputError, match=rf"points must contain only finite.*\({k}, 2\)"):
        T.apply(p)
    if _kernels._c_apply_affine is not None:
        assert _kernels.apply_affine(T.matrix, p)[1] is False
        p[k, 2] = 1e308  # huge but finite: no error (the result may overflow, as numpy's)
        assert _kernels.apply_affine(T.matrix, p)[1] is True


@pytest.mark.parametrize("build", [
    lambda: fg.Transform([[10**400, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
    lambda: as_points_array([[10**400, 2, 3]]),
    lambda: ros_stamp({"sec": 10**400, "nanosec": 0}),
])
def test_integers_too_large_for_a_float_are_a_clear_value_error(build):
    with pytest.raises(fg.InvalidInputError, match="must be|outside the int64"):
        build()
