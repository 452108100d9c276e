"""Review follow-ups on the core: rpy <-> quaternion, angles in degrees, inputs too large."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import framegraph as fg
from framegraph.wire import as_points_array, ros_stamp


def test_rpy_and_quaternion_both_ways_match_scipy():
    rng = np.random.default_rng(3)
    rpy = rng.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(50, 3))
    expected = Rotation.from_euler("xyz", rpy).as_quat()
    q = fg.quat_from_rpy(rpy)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", q, expected)), 1.0, atol=1e-12)
    assert (q[:, 3] >= 0).all()
    np.testing.assert_allclose(fg.rpy_from_quat(q), rpy, atol=1e-9)
    np.testing.assert_allclose(fg.quat_from_rpy(np.rad2deg(rpy), degrees=True), q, atol=1e-12)


def test_quat_angle_in_degrees():
    p = fg.quat_from_axis_angle([0, 0, 1], 0.0)
    q = fg.quat_from_axis_angle([0, 0, 1], 30, degrees=True)
    assert fg.quat_angle(p, q, degrees=True) == pytest.approx(30.0, abs=1e-9)


def test_quat_multiply_shape_mismatch_names_both_shapes():
    with pytest.raises(fg.InvalidInputError, match=r"\(2, 4\) and \(3, 4\)"):
        fg.quat_multiply(np.zeros((2, 4)), np.zeros((3, 4)))


@pytest.mark.parametrize("build", [
    lambda: fg.Transform([[10**400, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
    lambda: as_points_array([[10**400, 2, 3]]),
    lambda: ros_stamp({"sec": 10**400, "nanosec": 0}),
])
def test_integers_too_large_for_a_float_are_a_clear_value_error(build):
    with pytest.raises(fg.InvalidInputError, match="must be|outside the int64"):
        build()


def test_a_rotation_vector_whose_norm_overflows_is_refused_not_nan():
    with pytest.raises(fg.InvalidInputError, match="rotvec is too large"):
        fg.Transform.from_rotvec([1e308, 1e308, 0.0])
    with pytest.raises(fg.InvalidInputError, match="rotvec is too large"):
        fg.matrix_from_rotvec([1e308, 1e308, 0.0])
