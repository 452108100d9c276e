"""The float fast paths of quaternion and rpy wire bodies agree with
Transform.from_quaternion and Transform.from_rpy."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from framegraph import Transform
from framegraph.changes import AddFrame, RemoveEdge, SetEdge
from framegraph.wire import change_from_wire, change_to_wire, transform_from_wire

finite = st.floats(-1e6, 1e6, allow_nan=False)


@given(st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4),
       st.lists(finite, min_size=3, max_size=3), st.floats(-9e-4, 9e-4))
def test_fast_quaternion_path_matches_from_quaternion(q, t, off):
    q = np.array(q)
    if np.linalg.norm(q) < 1e-3:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    q = q / np.linalg.norm(q) * (1.0 + off)  # off unit norm, within the tolerance
    body = {"translation": list(t),
            "rotation": {"quaternion": dict(zip("xyzw", map(float, q), strict=True))}}
    got = transform_from_wire(body)
    want = Transform.from_quaternion(q, t)
    assert got.kind is want.kind
    np.testing.assert_allclose(got.matrix, want.matrix, rtol=0, atol=1e-12 * (1 + max(
        map(abs, t))))
    assert not got.matrix.flags.writeable


@given(st.lists(st.floats(-10, 10, allow_nan=False), min_size=3, max_size=3),
       st.one_of(st.none(), st.lists(finite, min_size=3, max_size=3)), st.booleans())
def test_fast_rpy_path_matches_from_rpy(rpy, t, degrees):
    if degrees:
        rpy = [a * 36.0 for a in rpy]
    body = {"rotation": {"rpy": rpy}, "degrees": degrees}
    if t is not None:
        body["translation"] = t
    from framegraph.wire import _rigid_from_rpy_floats

    assert _rigid_from_rpy_floats(rpy, t, degrees) is not None  # the fast path is taken
    got = transform_from_wire(body)
    want = Transform.from_rpy(rpy, t, degrees=degrees)
    assert got.kind is want.kind
    np.testing.assert_allclose(got.matrix, want.matrix, rtol=0, atol=1e-12 * (1 + max(
        map(abs, t or [0.0]))))
    assert not got.matrix.flags.writeable


def test_fast_path_leaves_bad_input_to_the_general_errors():
    import pytest

    from framegraph.errors import InvalidTransformError

    bad = {"translation": [0, 0, 0], "rotation": {"quaternion": {"x": 0, "y": 0, "z": 0,
                                                                 "w": 2}}}
    with pytest.raises(InvalidTransformError, match="unit norm"):
        transform_from_wire(bad)
    nan = {"translation": [float("nan"), 0, 0],
           "rotation": {"quaternion": {"x": 0, "y": 0, "z": 0, "w": 1}}}
    with pytest.raises(InvalidTransformError):
        transform_from_wire(nan)
    for rpy in ([0, 0], [0, 0, float("inf")], [0, 0, 1e308 * 10], [0, 0, 10**400]):
        with pytest.raises(InvalidTransformError):
            transform_from_wire({"translation": [0, 0, 0], "rotation": {"rpy": rpy}})


def test_change_records_round_trip_generically():
    m = Transform.from_translation([1, 2, 3]).matrix
    for c in (AddFrame("a", "spatial", "x"), RemoveEdge("a", "b"),
              SetEdge("a", "b", m, "rigid", 1.5, 2.0)):
        back = change_from_wire(change_to_wire(c))
        assert type(back) is type(c)
        for f in ("name", "parent", "child", "kind", "stamp", "ttl", "description"):
            assert getattr(back, f, None) == getattr(c, f, None)
    np.testing.assert_array_equal(change_from_wire(change_to_wire(
        SetEdge("a", "b", m, "rigid"))).matrix, m)
