"""``wire.rigid_parts`` in float math against the batch kernels it replaces.

The reference is the computation ``rigid_parts`` did before: ``T.as_quaternion()`` (Shepperd
through ``quaternion._from_matrix``, sign ``w >= 0`` by ``quaternion._canonical``) and
``euler_from_quat("xyz", q, warn=False)``, called here directly.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from api_helpers import make_client
from hypothesis import example, given
from hypothesis import strategies as st
from strategies import angles, axes, floats, rigid_transforms, translations, unit_quaternions

from framegraph import FrameGraph, Transform
from framegraph.errors import InvalidInputError
from framegraph.rotations import euler_from_quat
from framegraph.transform import TransformKind
from framegraph.wire import lookup_to_wire, rigid_parts

ATOL = 1e-12


def reference(T: Transform) -> dict:
    q = T.as_quaternion()
    return {"translation": T.translation.tolist(),
            "quaternion": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]),
                           "w": float(q[3])},
            "rpy": euler_from_quat("xyz", q, warn=False).tolist()}


def check(T: Transform) -> dict:
    """rigid_parts(T) has the reference's structure and values within 1e-12."""
    got, want = rigid_parts(T), reference(T)
    assert list(got) == ["translation", "quaternion", "rpy"]
    assert list(got["quaternion"]) == ["x", "y", "z", "w"]
    flat_got = [*got["translation"], *got["quaternion"].values(), *got["rpy"]]
    flat_want = [*want["translation"], *want["quaternion"].values(), *want["rpy"]]
    assert all(type(v) is float for v in flat_got)
    assert len(got["translation"]) == 3 and len(got["rpy"]) == 3
    np.testing.assert_allclose(flat_got, flat_want, rtol=0, atol=ATOL)
    assert got["quaternion"]["w"] >= 0.0
    return got


def rigid(R, t=(0.0, 0.0, 0.0)) -> Transform:
    m = np.eye(4)
    m[:3, :3] = R
    m[:3, 3] = t
    return Transform(m, "rigid")


# --------------------------------------------------------------------------- properties
@given(rigid_transforms())
def test_any_rigid_transform(T):
    check(T)


@given(unit_quaternions(), translations())
def test_quaternion_sign_is_canonical(q, t):
    # q and -q are one rotation: the same matrix, the same answer, w >= 0
    a = check(Transform.from_quaternion(q, t))
    b = check(Transform.from_quaternion(-q, t))
    np.testing.assert_allclose(list(a["quaternion"].values()), list(b["quaternion"].values()),
                               rtol=0, atol=ATOL)


@given(angles(), st.sampled_from([-1.0, 1.0]), floats(-1e-9, 1e-9), angles(), translations())
@example(0.3, 1.0, 0.0, -2.0, np.zeros(3))
@example(0.3, -1.0, 0.0, 2.0, np.zeros(3))
@example(np.pi, 1.0, 1e-9, np.pi, np.zeros(3))
def test_near_gimbal_lock(roll, side, delta, yaw, t):
    # pitch within 1e-9 of +-90 degrees: the reference's rule sets yaw to 0 and puts the
    # whole rotation into roll; the float path must take the same branch
    T = Transform.from_rpy([roll, side * np.pi / 2 + delta, yaw], t)
    got = check(T)
    assert got["rpy"][2] == 0.0
    assert abs(got["rpy"][1] - side * np.pi / 2) < 1e-6


@given(axes(), st.sampled_from([0.0, 1e-15, -1e-15, 1e-9]), translations())
def test_half_turns(axis, off, t):
    # 180-degree rotations: w is (about) 0, the sign rule falls back to x, y, z
    check(Transform.from_axis_angle(axis, np.pi + off, t))


@given(axes())
def test_exact_half_turns(n):
    # R = 2 n n^T - I is exactly symmetric: Shepperd gives w == 0 exactly, and the sign
    # rule then makes the first non-zero of x, y, z positive
    got = check(rigid(2.0 * np.outer(n, n) - np.eye(3)))
    q = got["quaternion"]
    assert q["w"] == 0.0
    first = next(v for v in (q["x"], q["y"], q["z"]) if v != 0.0)
    assert first > 0


def test_multiples_of_an_eighth_turn():
    # every rpy at multiples of 45 degrees (729): exact half turns, gimbal lock, angles at
    # +-pi, where the last bit of an arctangent decides whether the wrap gives pi or -pi
    # (with math.atan2 instead of numpy's, rpy (0, 135, 90) degrees came back as roll
    # +180 where the batch path gives -180, on a CPU where numpy has its own SIMD arctan2)
    for k in itertools.product(range(-4, 5), repeat=3):
        check(Transform.from_rpy(np.array(k) * (np.pi / 4)))


# --------------------------------------------------------------------------- fixed cases
def test_identity():
    got = check(Transform.identity())
    assert got == {"translation": [0.0, 0.0, 0.0],
                   "quaternion": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                   "rpy": [0.0, 0.0, 0.0]}


@pytest.mark.parametrize("axis", [a for a in itertools.product([-1, 0, 1], repeat=3) if any(a)])
@pytest.mark.parametrize("angle", [np.pi, -np.pi, np.pi / 2, -np.pi / 2])
def test_axis_aligned_turns(axis, angle):
    check(Transform.from_axis_angle(axis, angle))


def test_signed_permutations():
    # every rotation that maps axes to axes (24), with the matrices entered exactly
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product([-1.0, 1.0], repeat=3):
            R = np.zeros((3, 3))
            R[range(3), perm] = signs
            if np.linalg.det(R) > 0:
                check(rigid(R, [1.0, -2.0, 3.0]))


def test_not_rigid():
    none = {"translation": None, "quaternion": None, "rpy": None}
    assert rigid_parts(Transform.from_scale(2.0)) == none
    assert rigid_parts(Transform.from_intrinsics(500.0, 500.0, 320.0, 240.0)) == none


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_not_finite_raises_as_before(bad):
    m = np.eye(4)
    m[0, 1] = bad
    T = Transform._trusted(m, TransformKind.RIGID)
    with pytest.raises(InvalidInputError) as want:
        reference(T)
    with pytest.raises(InvalidInputError) as got:
        rigid_parts(T)
    assert str(got.value) == str(want.value)


# --------------------------------------------------------------------------- lookups
def _dynamic_graph() -> FrameGraph:
    g = FrameGraph()
    g.set_transform("world", "base", Transform.from_rpy([0.1, -0.2, 0.3], [1.0, 2.0, 3.0]))
    for k in range(11):
        s = k / 10
        g.set_transform("base", "arm", Transform.from_rpy([s, 2 * s, -3 * s], [s, 0, 0]), s)
    return g


def test_lookup_to_wire_of_a_dynamic_lookup():
    g = _dynamic_graph()
    for time in (0.0, 0.05, 0.37, 0.5, 0.999, 1.0):
        res = g.lookup("world", "arm", time)
        T = res.transform
        got = lookup_to_wire(res)
        assert list(got) == ["target", "source", "matrix", "kind", "path", "time", "time_ns",
                             "translation", "quaternion", "rpy"]
        assert got["time_ns"] == res.time_ns
        assert got["matrix"] == T.matrix.tolist()
        assert got["time"] == time and got["path"] == ["world", "base", "arm"]
        parts = {k: got[k] for k in ("translation", "quaternion", "rpy")}
        assert parts == rigid_parts(T)
        check(T)


def test_dynamic_lookup_over_the_api():
    g = _dynamic_graph()
    with make_client(graph=g) as client:
        for time in (0.05, 0.5, 0.95):
            r = client.get("/lookup", params={"target": "world", "source": "arm", "time": time})
            assert r.status_code == 200, r.text
            got = r.json()
            res = g.lookup("world", "arm", time)
            want = {"target": "world", "source": "arm", "matrix": res.transform.matrix.tolist(),
                    "kind": "rigid", "path": ["world", "base", "arm"], "time": time,
                    "time_ns": res.time_ns, **reference(res.transform)}
            assert list(got) == list(want)
            for key in ("target", "source", "matrix", "kind", "path", "time", "time_ns"):
                assert got[key] == want[key]
            flat = [*got["translation"], *got["quaternion"].values(), *got["rpy"]]
            flat_want = [*want["translation"], *want["quaternion"].values(), *want["rpy"]]
            np.testing.assert_allclose(flat, flat_want, rtol=0, atol=ATOL)
            assert json.loads(r.content) == got and math.isfinite(sum(flat))
