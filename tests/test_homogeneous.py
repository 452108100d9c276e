"""Homogeneous coordinates (notes, "Coordonnees homogenes") and 2D transforms (A, B, C)."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from strategies import (
    affine_transforms,
    angles,
    assert_close,
    floats,
    invertible_transforms,
    plane_with_points,
    point_batches,
    rigid_transforms,
    similarity_transforms,
    spatial_transforms,
    vectors,
)

from framegraph import (
    InvalidInputError,
    InvalidTransformError,
    NotInvertibleError,
    PointAtInfinityError,
    Transform,
    TransformKind,
    from_homogeneous,
    rot2d,
    rot2d_homogeneous,
    to_homogeneous,
    transform_points_2d,
    translation2d,
)
from framegraph.errors import error_from_code

nonzero_h = st.one_of(floats(-100.0, -1e-3), floats(1e-3, 100.0))


def batches(width: int, max_rows: int = 6, bound: float = 10.0):
    return st.integers(1, max_rows).flatmap(
        lambda n: hnp.arrays(np.float64, (n, width), elements=floats(-bound, bound)))


# --------------------------------------------------------------------------- to / from
@pytest.mark.parametrize("width", [2, 3])
@given(data=st.data())
def test_round_trip_for_any_nonzero_h(width, data):
    p = data.draw(batches(width))
    h = data.draw(nonzero_h)
    ph = to_homogeneous(p, h=h)
    assert ph.shape == (len(p), width + 1)
    assert_close(ph[:, :-1], h * p, rtol=1e-15)
    np.testing.assert_array_equal(ph[:, -1], h)
    assert_close(from_homogeneous(ph), p, rtol=1e-12, atol=1e-12)


@given(batches(4), nonzero_h)
def test_scaling_a_homogeneous_point_does_not_move_it(ph, k):
    assume(np.all(np.abs(ph[:, 3]) > 1e-3))
    assert_close(from_homogeneous(k * ph), from_homogeneous(ph), rtol=1e-12,
                 atol=1e-9)


def test_pinned_values():
    np.testing.assert_array_equal(to_homogeneous([1.0, 2.0, 3.0]), [1, 2, 3, 1])
    np.testing.assert_array_equal(to_homogeneous([[1.0, 2.0]]), [[1, 2, 1]])
    np.testing.assert_array_equal(to_homogeneous([[1.0, 2.0]], h=2.0), [[2, 4, 2]])
    np.testing.assert_array_equal(from_homogeneous([[2.0, 4.0, 6.0, 2.0]]), [[1, 2, 3]])
    np.testing.assert_array_equal(from_homogeneous([6.0, -3.0, 3.0]), [2, -1])
    # h = 0: a direction, kept as given
    np.testing.assert_array_equal(to_homogeneous([[1.0, 2.0, 3.0]], h=0.0), [[1, 2, 3, 0]])


def test_point_at_infinity_names_the_row():
    with pytest.raises(PointAtInfinityError, match="row 2 has h = 0"):
        from_homogeneous([[1.0, 2.0, 3.0, 1.0], [1.0, 2.0, 3.0, -1.0], [1.0, 0.0, 0.0, 0.0]])
    with pytest.raises(PointAtInfinityError, match="row 0"):
        from_homogeneous([1.0, 2.0, 0.0])
    with pytest.raises(ValueError, match="point at infinity"):    # a ValueError subclass
        from_homogeneous(to_homogeneous([[1.0, 2.0, 3.0]], h=0.0))
    with pytest.raises(PointAtInfinityError) as e:
        from_homogeneous([[0.0, 0.0, 0.0, 2.0], [1.0, 1.0, 1.0, 0.0]])
    assert e.value.details["index"] == 1


def test_empty_batches():
    assert to_homogeneous(np.zeros((0, 3))).shape == (0, 4)
    assert to_homogeneous(np.zeros((0, 2))).shape == (0, 3)
    assert from_homogeneous(np.zeros((0, 4))).shape == (0, 3)
    assert from_homogeneous(np.zeros((0, 3))).shape == (0, 2)
    assert transform_points_2d(np.eye(3), np.zeros((0, 2))).shape == (0, 2)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_rejected_naming_the_argument(bad):
    with pytest.raises(ValueError, match=r"points must contain only finite.*index \(0, 1\)"):
        to_homogeneous([[1.0, bad, 3.0]])
    with pytest.raises(ValueError, match="points"):
        from_homogeneous([[1.0, 2.0, 3.0, bad]])
    with pytest.raises(ValueError, match=r"\bh\b"):
        to_homogeneous([[1.0, 2.0, 3.0]], h=bad)
    with pytest.raises(ValueError, match="matrix"):
        transform_points_2d(np.full((3, 3), bad), [[1.0, 2.0]])
    with pytest.raises(ValueError, match="points"):
        transform_points_2d(np.eye(3), [[bad, 2.0]])


def test_wrong_shapes_rejected():
    with pytest.raises(InvalidInputError, match=r"\(N, 2\) or \(N, 3\).*got \(2, 4\)"):
        to_homogeneous(np.zeros((2, 4)))
    with pytest.raises(InvalidInputError, match=r"\(N, 3\) or \(N, 4\).*got \(2, 2\)"):
        from_homogeneous(np.zeros((2, 2)))
    with pytest.raises(InvalidInputError, match=r"\(N, 3\)"):
        from_homogeneous(np.zeros((2, 2, 4)))
    with pytest.raises(InvalidInputError, match=r"3, 3\)"):
        transform_points_2d(np.eye(4), [[1.0, 2.0]])
    with pytest.raises(InvalidInputError, match=r"\(N, 2\) or \(N, 3\)"):
        transform_points_2d(np.eye(3), [[1.0, 2.0, 3.0, 4.0]])


# --------------------------------------------------------------------------- 2D transforms
@given(angles(), batches(2))
def test_rotation_2d_on_points(theta, p):
    c, s = math.cos(theta), math.sin(theta)
    expected = np.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1]], axis=1)
    assert_close(transform_points_2d(rot2d_homogeneous(theta), p), expected,
                 atol=1e-12)
    assert_close(p @ rot2d(theta).T, expected, atol=1e-12)
    # lengths are kept
    assert_close(np.linalg.norm(expected, axis=1), np.linalg.norm(p, axis=1),
                 atol=1e-12)


@given(vectors(2, -10, 10), batches(2))
def test_translation_2d_on_points(t, p):
    assert_close(transform_points_2d(translation2d(*t), p), p + t, atol=1e-12)


@given(angles(), vectors(2, -10, 10), batches(2))
def test_composed_2d_transforms_post_multiply(theta, t, p):
    # notes C: ^A N = R(theta) T ^C N -- translate first (in B), then rotate
    M = rot2d_homogeneous(theta) @ translation2d(*t)
    expected = (p + t) @ rot2d(theta).T
    assert_close(transform_points_2d(M, p), expected, atol=1e-11)
    assert_close(
        transform_points_2d(rot2d_homogeneous(theta), transform_points_2d(translation2d(*t), p)),
        expected, atol=1e-11)


def test_2d_pinned():
    assert_close(
        transform_points_2d(rot2d_homogeneous(90, degrees=True), [[1.0, 0.0]]), [[0, 1]],
        atol=1e-15)
    M = translation2d(1.0, 2.0) @ rot2d_homogeneous(90, degrees=True)
    assert_close(transform_points_2d(M, [3.0, 0.0]), [1.0, 5.0], atol=1e-15)
    # homogeneous input is multiplied as is, h = 0 rows ignore the translation
    out = transform_points_2d(translation2d(5.0, 5.0), [[1.0, 2.0, 1.0], [1.0, 2.0, 0.0]])
    np.testing.assert_array_equal(out, [[6, 7, 1], [1, 2, 0]])


def test_projective_2d_divides_by_h():
    M = np.eye(3)
    M[2] = [1.0, 0.0, 1.0]                                  # h' = x + 1
    assert_close(transform_points_2d(M, [[1.0, 4.0], [3.0, 8.0]]),
                 [[0.5, 2.0], [0.75, 2.0]])
    with pytest.raises(PointAtInfinityError, match="row 1 has h = 0"):
        transform_points_2d(M, [[1.0, 4.0], [-1.0, 4.0]])


# --------------------------------------------------------------------------- 3D transforms
@given(invertible_transforms(), point_batches())
def test_transform_apply_agrees_with_homogeneous_helpers(T, p):
    ph = T.apply(to_homogeneous(p))
    assume(np.all(np.abs(ph[:, 3]) > 1e-3))
    assert_close(from_homogeneous(ph), T.apply(p), rtol=1e-9, atol=1e-9)


@given(invertible_transforms(), point_batches(), nonzero_h)
def test_any_homogeneous_scale_gives_the_same_point(T, p, h):
    a = T.apply(to_homogeneous(p))
    b = T.apply(to_homogeneous(p, h=h))
    assume(np.all(np.abs(a[:, 3]) > 1e-3))
    assert_close(from_homogeneous(b), from_homogeneous(a), rtol=1e-9, atol=1e-8)


def test_h_zero_rows_get_only_the_linear_part():
    A = np.array([[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.0, 3.0]])
    m = np.eye(4)
    m[:3, :3] = A
    m[:3, 3] = [10.0, -20.0, 30.0]
    T = Transform(m)
    d = np.array([[1.0, 1.0, 1.0, 0.0], [0.0, -2.0, 4.0, 0.0]])
    out = T.apply(d)
    assert_close(out[:, :3], d[:, :3] @ A.T)
    np.testing.assert_array_equal(out[:, 3], [0.0, 0.0])
    with pytest.raises(PointAtInfinityError, match="row 0"):
        from_homogeneous(out)


def test_h_zero_rows_pinned_rigid():
    T = Transform.from_rpy([0, 0, 90], [10.0, 20.0, 30.0], degrees=True)
    out = T.apply([[1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 1.0]])
    assert_close(out, [[0, 1, 0, 0], [10, 21, 30, 1]], atol=1e-14)


def test_projective_point_sent_to_infinity():
    m = np.eye(4)
    m[3] = [0.0, 0.0, 1.0, 0.0]                                  # h' = z
    T = Transform(m)
    assert_close(T.apply([[2.0, 4.0, 2.0]]), [[1.0, 2.0, 1.0]])
    with pytest.raises(PointAtInfinityError, match="row 1 has h = 0"):
        T.apply([[2.0, 4.0, 2.0], [1.0, 1.0, 0.0]])


# --------------------------------------------------------------------------- projection (M)
@given(floats(10, 2000), floats(10, 2000), floats(-500, 500), floats(-500, 500),
       floats(-5, 5), point_batches(), floats(0.1, 100.0))
def test_intrinsics_projection_gives_pixels_and_depth(fx, fy, cx, cy, skew, xy, z):
    P = Transform.from_intrinsics(fx, fy, cx, cy, skew=skew)
    assert P.kind is TransformKind.PROJECTION and P.is_projection and P.is_perspective
    X = xy.copy()
    X[:, 2] = z
    pix, depth = P.project(X)
    u = fx * X[:, 0] / z + skew * X[:, 1] / z + cx
    v = fy * X[:, 1] / z + cy
    assert_close(pix, np.stack([u, v], axis=1), rtol=1e-12, atol=1e-9)
    assert_close(depth, z, rtol=1e-15)
    uvs = P.apply(X)                                  # homogeneous pixels [u, v, s]
    assert_close(uvs[:, :2] / uvs[:, 2:], pix, rtol=1e-12, atol=1e-9)
    one_pix, one_depth = P.project(X[0])
    # one row and a batch may round differently (BLAS): equal to rounding, not bit for bit
    assert_close(one_pix, pix[0], rtol=1e-12, atol=1e-9)
    assert one_depth == pytest.approx(depth[0], rel=1e-15)


@given(rigid_transforms(), point_batches())
def test_projection_after_extrinsics(T, X):
    P = Transform.from_intrinsics(600, 600, 320, 240)
    cam = T.apply(X)
    assume(np.all(np.abs(cam[:, 2]) > 1e-3))
    pix, depth = (P @ T).project(X)
    pix2, depth2 = P.project(cam)
    assert_close(pix, pix2, rtol=1e-9, atol=1e-6)
    assert_close(depth, depth2, rtol=1e-9, atol=1e-9)


def test_perspective_flag_and_degenerate_depth():
    ortho = Transform(np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]]))
    assert ortho.kind is TransformKind.PROJECTION and not ortho.is_perspective
    assert not Transform.identity().is_perspective
    P = Transform.from_intrinsics(100, 100, 50, 50)
    pix, depth = P.project([[1.0, 1.0, 0.0], [0.0, 0.0, -2.0]])
    assert np.isnan(pix[0]).all() and depth[0] == 0.0
    assert depth[1] == -2.0                           # behind the camera: s < 0
    assert_close(pix[1], [50, 50])
    with pytest.raises(InvalidTransformError, match="project"):
        Transform.identity().project([1.0, 2.0, 3.0])
    for bad in ({"fx": 0.0}, {"fy": -1.0}):
        args = {"fx": 1.0, "fy": 1.0, "cx": 0.0, "cy": 0.0, **bad}
        with pytest.raises(InvalidInputError, match="must be > 0"):
            Transform.from_intrinsics(**args)


@given(spatial_transforms(), point_batches())
def test_directions_ignore_translation(T, v):
    A, t = T.matrix[:3, :3], T.matrix[:3, 3]
    assume(np.linalg.norm(t) > 1e-3)
    expected = v @ A.T
    assert_close(T.apply_vectors(v), expected, atol=1e-12)
    hom = T.apply(np.hstack([v, np.zeros((len(v), 1))]))        # rows with h = 0
    assert_close(hom[:, :3], expected, atol=1e-12)
    np.testing.assert_array_equal(hom[:, 3], 0.0)
    moved = Transform.from_translation(t).apply(np.hstack([v, np.zeros((len(v), 1))]))
    np.testing.assert_array_equal(moved[:, :3], v)               # translation has no effect


# --------------------------------------------------------------------------- planes (section I)
# a plane [n, d] is a homogeneous covector: n.x + d = 0 is [n, d] . [x, 1] = 0
@given(st.one_of(rigid_transforms(), similarity_transforms(), affine_transforms()),
       plane_with_points())
def test_points_on_a_plane_stay_on_the_transformed_plane(T, plane_pts):
    plane, x = plane_pts
    out = T.apply_planes(plane)
    assert out.shape == (4,)
    assert np.linalg.norm(out[:3]) == pytest.approx(1.0, abs=1e-12)
    residual = T.apply(x) @ out[:3] + out[3]
    assert_close(residual, 0.0, atol=1e-8)


@given(rigid_transforms(), plane_with_points())
def test_rigid_plane_formula_of_the_notes(T, plane_pts):
    plane, _ = plane_pts
    R, t = T.matrix[:3, :3], T.matrix[:3, 3]
    k = np.linalg.norm(plane[:3])
    n, d = plane[:3] / k, plane[3] / k
    n2 = R @ n
    assert_close(T.apply_planes(plane), np.concatenate([n2, [d - n2 @ t]]),
                 atol=1e-12)
    # d' = d - n^T R^T t (the notes' form)
    assert T.apply_planes(plane)[3] == pytest.approx(d - n @ R.T @ t, abs=1e-9)


@given(affine_transforms(), plane_with_points())
def test_general_plane_is_the_inverse_transpose(T, plane_pts):
    plane, _ = plane_pts
    ref = np.linalg.inv(T.matrix).T @ plane
    ref /= np.linalg.norm(ref[:3])
    assert_close(T.apply_planes(plane[None, :])[0], ref, atol=1e-9)


def test_plane_with_zero_normal_rejected():
    with pytest.raises(InvalidInputError, match="row 1 has a zero normal"):
        Transform.identity().apply_planes([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------- the error tree
def test_core_errors_are_value_errors_with_structured_details():
    assert issubclass(PointAtInfinityError, InvalidInputError)
    assert issubclass(InvalidTransformError, InvalidInputError)
    assert issubclass(InvalidInputError, ValueError) and issubclass(NotInvertibleError, ValueError)
    with pytest.raises(PointAtInfinityError) as e:
        from_homogeneous([[1.0, 2.0, 3.0, 0.0]])
    assert e.value.details == {"field": "points", "index": 0}
    body = e.value.to_dict()
    assert body["code"] == "invalid_input" and "h = 0" in body["message"]
    again = pickle.loads(pickle.dumps(e.value))
    assert type(again) is PointAtInfinityError and again.details == e.value.details
    assert isinstance(error_from_code("not_invertible", "singular"), NotInvertibleError)
    with pytest.raises(NotInvertibleError) as e:
        Transform(np.diag([1.0, 1.0, 0.0, 1.0])).inverse()
    assert e.value.code == "not_invertible" and e.value.details["kind"] == "affine"
