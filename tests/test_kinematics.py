"""JointKernel (framegraph/_kinematics.py): joint matrices ``origin @ motion(axis, q)``.

Checked against Rodrigues' rotation (scipy) on random joints, and the C build of the
whole-arm rotations (``framegraph._ckernels.joint_poses``, what joint-state samples are
made of) against what ``Sample.parts()`` computes from the numpy matrix.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import framegraph._kinematics as kinematics_module
from framegraph import Transform
from framegraph._kinematics import JointKernel
from framegraph.history import Sample


def _joints(seed: int, n: int):
    rng = np.random.default_rng(seed)
    joints = []
    for _ in range(n):
        origin = np.eye(4)
        origin[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        origin[:3, 3] = rng.uniform(-1, 1, 3)
        axis = rng.normal(size=3)
        joints.append((str(rng.choice(["revolute", "continuous", "prismatic"])), origin,
                       axis / np.linalg.norm(axis)))
    return joints, rng


def _expected(jtype, origin, axis, q):
    motion = np.eye(4)
    if jtype == "prismatic":
        motion[:3, 3] = q * axis
    else:
        motion[:3, :3] = Rotation.from_rotvec(q * axis).as_matrix()
    return origin @ motion


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 9))
def test_joint_matrices_are_origin_times_motion(seed, n):
    joints, rng = _joints(seed, n)
    kernel = JointKernel(joints)
    q = rng.uniform(-4, 4, n).tolist()
    rows = kernel.matrices_at(list(range(n)), q)
    for (jtype, origin, axis), x, m in zip(joints, q, rows, strict=True):
        assert np.allclose(m, _expected(jtype, origin, axis, x), atol=1e-12)
        assert not m.flags.writeable
    # a few joints alone (the gathered product) give the same matrices
    some = sorted(rng.choice(n, max(1, n // 3), replace=False).tolist())
    for i, m in zip(some, kernel.matrices_at(some, q), strict=True):
        assert np.allclose(m, rows[i], atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 9))
def test_the_c_parts_are_those_a_sample_of_the_numpy_matrix_computes(seed, n):
    """``parts_at`` (C) against ``matrices_at`` (numpy): the rotation a sample of that
    matrix would decompose to (to an ulp: the two sum P + cos q U + sin q V + q W in
    their own orders), and the matrix's translation."""
    if kinematics_module._joint_poses_c is None:
        pytest.skip("built without a C compiler")
    joints, rng = _joints(seed, n)
    kernel = JointKernel(joints)
    q = rng.uniform(-4, 4, n).tolist()
    index = list(range(n))
    parts = kernel.parts_at(index, q)
    assert len(parts) == n
    for m, p in zip(kernel.matrices_at(index, q), parts, strict=True):
        (qa, ta, sa), (qb, tb, sb) = p, Sample(0, Transform(m)).parts()
        assert sa == sb == 1.0
        assert np.allclose(qa, qb, rtol=0, atol=1e-15) and np.allclose(ta, tb, rtol=0, atol=1e-15)
    if n > 2:  # one joint of many: the numpy gather of matrices_at, not the C pass
        assert kernel.parts_at([0], q) is None


def test_an_unsupported_call_is_refused_with_a_clear_error():
    if kinematics_module._joint_poses_c is None:
        pytest.skip("built without a C compiler")
    kernel = JointKernel(_joints(1, 3)[0])
    with pytest.raises(ValueError, match="joint_poses needs basis"):
        kinematics_module._joint_poses_c(kernel.basis, [0.0, 0.0])
