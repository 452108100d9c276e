"""Run every ``examples/*.py`` and check the numbers it prints.

Each script runs in a subprocess with ``sys.executable``; it must exit 0 and print the
expected values. The expected values are computed here with plain numpy, from the
course-note formulas, never copied from a script's output. Scripts print results as
``label = value`` (numpy's array format, 6 decimals); :func:`read` parses them back.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
ATOL = 2e-6          # the scripts print 6 decimals
_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


# --------------------------------------------------------------------------- helpers
def run(name: str) -> str:
    env = dict(os.environ)
    # import this checkout's framegraph whether or not (or however) it is installed
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    proc = subprocess.run([sys.executable, str(EXAMPLES / name)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, (f"{name} exited {proc.returncode}\nstdout:\n{proc.stdout}"
                                  f"\nstderr:\n{proc.stderr}")
    return proc.stdout


def read(out: str, label: str) -> np.ndarray:
    """The numbers printed after ``label = `` (an array over several lines, or a scalar)."""
    prefix = f"{label} = "
    starts = [m.end() for m in re.finditer(rf"^{re.escape(prefix)}", out, flags=re.M)]
    assert len(starts) == 1, f"expected one line starting {prefix!r}; output:\n{out}"
    rest = out[starts[0]:]
    if rest.startswith("["):
        depth = 0
        for i, ch in enumerate(rest):
            depth += {"[": 1, "]": -1}.get(ch, 0)
            if depth == 0:
                rest = rest[:i + 1]
                break
    else:
        rest = rest.splitlines()[0]
    return np.array([float(x) for x in _NUMBER.findall(rest)])


def check(out: str, label: str, expected) -> None:
    got = read(out, label)
    want = np.asarray(expected, dtype=float).reshape(-1)
    assert got.shape == want.shape, f"{label}: got {got.size} numbers, expected {want.size}"
    assert np.allclose(got, want, rtol=0, atol=ATOL * max(1.0, np.abs(want).max())), (
        f"{label}: printed {got}, expected {want}")


def says(out: str, line: str) -> None:
    assert re.search(rf"^{re.escape(line)}$", out, flags=re.M), (
        f"expected the line {line!r}; output:\n{out}")


def rot(axis: str, degrees: float) -> np.ndarray:
    """Section D's elementary rotations, written out."""
    a = np.deg2rad(degrees)
    c, s = np.cos(a), np.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def hom(R=None, t=None) -> np.ndarray:
    m = np.eye(4)
    if R is not None:
        m[:3, :3] = R
    if t is not None:
        m[:3, 3] = t
    return m


def hamilton(p, q) -> np.ndarray:
    """Section N's product on [x, y, z, w]: v3 = w1 v2 + w2 v1 + v1 x v2, w3 = w1 w2 - v1.v2."""
    v1, w1, v2, w2 = np.asarray(p[:3]), p[3], np.asarray(q[:3]), q[3]
    return np.r_[w1 * v2 + w2 * v1 + np.cross(v1, v2), w1 * w2 - v1 @ v2]


def quat(axis, degrees) -> np.ndarray:
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    h = np.deg2rad(degrees) / 2
    return np.r_[np.sin(h) * n, np.cos(h)]


def rodrigues(axis, degrees) -> np.ndarray:
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    a = np.deg2rad(degrees)
    K = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return np.cos(a) * np.eye(3) + (1 - np.cos(a)) * np.outer(n, n) + np.sin(a) * K


# --------------------------------------------------------------------------- expectations
def expect_composed_change_of_frame(out: str) -> None:
    T = hom(t=[0, 2, 1]) @ hom(rot("x", 90)) @ hom(rot("y", 90)) @ hom(rot("z", 90))
    N_e = np.array([1.0, 2.0, 3.0])
    N_a = (T @ np.r_[N_e, 1])[:3]
    check(out, "T_a_e", T)
    check(out, "N_e", N_e)
    check(out, "N_a", N_a)
    check(out, "N_a", [3.0, 0.0, 2.0])          # worked by hand: R = [[0,0,1],[0,-1,0],[1,0,0]]
    check(out, "N_e via product of inverses", N_e)
    check(out, "N_e via Transform.inverse()", N_e)
    check(out, "T_e_a", np.linalg.inv(T))
    check(out, "-R^T t", -T[:3, :3].T @ T[:3, 3])
    says(out, "T_a_e kind: rigid")
    says(out, "inverses agree: True")
    says(out, "round trip exact: True")


def expect_non_commutativity(out: str) -> None:
    xy, yx = rot("x", 90) @ rot("y", 90), rot("y", 90) @ rot("x", 90)
    assert not np.allclose(xy, yx)
    check(out, "Rx(90) Ry(90)", xy)
    check(out, "Ry(90) Rx(90)", yx)
    check(out, "Rx Ry e_x", xy[:, 0])
    check(out, "Ry Rx e_x", yx[:, 0])
    qx, qy = quat([1, 0, 0], 90), quat([0, 1, 0], 90)
    check(out, "q_x q_y [x, y, z, w]", hamilton(qx, qy))
    check(out, "q_y q_x [x, y, z, w]", hamilton(qy, qx))
    says(out, "commute: False")
    says(out, "Transform product matches matrix product: True")
    says(out, "R(q_x q_y) == Rx Ry: True")


def expect_quaternion_rotation(out: str) -> None:
    axis, theta, N = [1.0, 2.0, 2.0], 50.0, np.array([0.5, -1.0, 2.0])
    q = quat(axis, theta)
    rotated = rodrigues(axis, theta) @ N
    literal = hamilton(hamilton(q, np.r_[N, 0.0]), np.r_[-q[:3], q[3]])
    assert np.allclose(literal[:3], rotated) and abs(literal[3]) < 1e-12
    check(out, "q [x, y, z, w]", q)
    check(out, "N", N)
    for label in ("q N q^-1", "Quaternion.rotate", "R_outer N", "R_skew N", "R(q) N"):
        check(out, label, rotated)
    q3 = quat(axis, 3 * theta)
    assert np.allclose(hamilton(hamilton(q, q), q), q3)
    check(out, "q^3 [x, y, z, w]", q3)
    check(out, "q(3 theta) [x, y, z, w]", q3)
    check(out, "q^3 N", rodrigues(axis, 3 * theta) @ N)
    check(out, "q q q N", rodrigues(axis, 3 * theta) @ N)
    for line in ("all agree: True", "-q rotates the same: True",
                 "q^3 is the rotation by 3 theta: True", "q ** 3 == q * q * q: True"):
        says(out, line)
    assert "'x': " in out and "'w': " in out      # the wire form names its fields


def expect_plane_change_of_frame(out: str) -> None:
    R = rot("z", 60) @ rot("y", 45) @ rot("x", 30)      # rpy (30, 45, 60), fixed axes
    t = np.array([1.0, -2.0, 0.5])
    n, d = np.array([1.0, 2.0, 2.0]) / 3, -1.0
    n2 = R @ n
    d2 = d - n2 @ t
    assert np.isclose(d2, d - n @ R.T @ t)             # the notes' second form
    x_b = -d * n + np.array([2.0, -1.0, 0.0])
    assert np.isclose(n2 @ (R @ x_b + t) + d2, 0.0)
    check(out, "plane_b [n, d]", np.r_[n, d])
    check(out, "plane_a [n', d']", np.r_[n2, d2])
    check(out, "n' = R n", n2)
    check(out, "d' = d - n'.t", d2)
    check(out, "n.x_b + d", 0.0)
    check(out, "n'.x_a + d'", 0.0)
    check(out, "distance in B", 0.75)
    check(out, "distance in A", 0.75)


def expect_projection(out: str) -> None:
    K = np.array([[800.0, 0, 320], [0, 820, 240], [0, 0, 1]])
    p_cam = np.array([0.2, -0.1, 2.0])
    uvs = K @ p_cam
    check(out, "[u, v, s]", uvs)
    check(out, "pixel (u/s, v/s)", uvs[:2] / uvs[2])
    check(out, "pixel (u/s, v/s)", [400.0, 199.0])     # by hand: (160 + 640, -82 + 480) / 2
    check(out, "depth s", uvs[2])
    R = rot("z", -90) @ rot("y", 0) @ rot("x", -90)
    t = np.array([0.1, 0.2, 0.5])
    P = K @ np.c_[R, t]
    p_world = R.T @ (p_cam - t)
    check(out, "K [R | t]", P)
    check(out, "p_world", p_world)
    uvs_w = P @ np.r_[p_world, 1]
    check(out, "pixel from world", uvs_w[:2] / uvs_w[2])
    M = np.array([[2.0, 0.5, 0.1, 1.0], [0.0, 1.5, -0.3, 2.0], [0.1, 0.2, 1.0, 4.0]])
    pts = np.array([[1.0, 2.0, 3.0], [-1.0, 0.5, 2.0]])
    h = np.c_[pts, np.ones(2)] @ M.T
    check(out, "[u, v, s] rows", h)
    check(out, "pixels", h[:, :2] / h[:, 2:])
    check(out, "s", h[:, 2])
    says(out, "kind: projection, perspective: True")
    says(out, f"general: kind projection, det A = {np.linalg.det(M[:, :3]):.6f}, "
              "perspective: True")


# --------------------------------------------------------------------------- the lab examples
# The lab's geometry numbers come from framegraph.lab; every composition below is numpy.
def rpy(translation, rpy_deg) -> np.ndarray:
    r, p, y = rpy_deg
    return hom(rot("z", y) @ rot("y", p) @ rot("x", r), translation)


def joint(offset, axis, q) -> np.ndarray:
    return hom(rodrigues(axis, np.rad2deg(q)), offset)


def forward_kinematics(q) -> np.ndarray:
    """T_world_tool for joint angles q (radians): base, three joints, the tool offset."""
    from framegraph import lab

    T = rpy(*lab.ARM_MOUNT) @ rpy(*lab.ARM_BASE)
    for offset, axis, angle in zip(lab.LINK_OFFSETS, lab.JOINT_AXES, q, strict=True):
        T = T @ joint(offset, axis, angle)
    return T @ rpy(*lab.TOOL)


def K(fx, fy, cx, cy) -> np.ndarray:
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def expect_lab_stream_joint_states(out: str) -> None:
    says(out, "samples sent = 150")
    says(out, "batches = 5")
    says(out, "path: world -> arm_mount -> arm_base -> link1 -> link2 -> link3 -> tool")
    q25, q26 = read(out, "q at sample 25"), read(out, "q at sample 26")
    check(out, "T_world_tool at sample 25", forward_kinematics(q25))
    # one axis per joint: slerp between two samples is the mean angle
    check(out, "T_world_tool between samples 25 and 26", forward_kinematics((q25 + q26) / 2))
    check(out, "tool tip in world at sample 25", forward_kinematics(q25)[:3, 3])


def expect_lab_project_marker(out: str) -> None:
    from framegraph import lab

    corners = read(out, "marker corners in marker").reshape(-1, 3)
    T_cam_marker = np.linalg.inv(rpy(*lab.TABLE_CAMERA)) @ rpy(*lab.MARKER)
    p_cam = (T_cam_marker @ np.c_[corners, np.ones(len(corners))].T)[:3].T
    uvs = p_cam @ K(*lab.TABLE_INTRINSICS).T
    check(out, "pixels", uvs[:, :2] / uvs[:, 2:])
    check(out, "depth", p_cam[:, 2])
    check(out, "marker centre in table_camera", T_cam_marker[:3, 3])
    says(out, "all in front: True")


def expect_lab_backproject_pixel(out: str) -> None:
    from framegraph import lab

    pixels = read(out, "pixels").reshape(-1, 2)
    T_table_cam = rpy(*lab.TABLE_CAMERA)
    d_cam = (np.linalg.inv(K(*lab.TABLE_INTRINSICS)) @ np.c_[pixels, np.ones(2)].T).T
    d = d_cam @ T_table_cam[:3, :3].T
    o = T_table_cam[:3, 3]
    hits = o + d * (-o[2] / d[:, 2:])          # where o + s d meets z = 0
    check(out, "on the table, in table", hits)
    check(out, "on the table, in world", hits + np.asarray(lab.TABLE[0]))
    check(out, "ray origins in table", np.tile(o, (2, 1)))
    check(out, "ray directions in table", d / np.linalg.norm(d, axis=1, keepdims=True))
    says(out, "both hit: True")


def expect_lab_check_calibration(out: str) -> None:
    from framegraph import lab

    says(out, "loops = 1")
    loop = re.search(r"^loop: (.*)$", out, flags=re.M).group(1).split(" -> ")
    assert loop[0] == loop[-1]
    assert set(loop) == {"world", "table", "table_camera", "arm_base", "arm_mount"}
    # the loop's rotation residual is the calibration's error, whichever frame it starts at
    check(out, "rotation error deg", lab.CALIBRATION_ERROR[1])
    err_mm = read(out, "translation error mm")[0]
    assert 0 < err_mm < 1.0
    says(out, "within 1 mm and 0.1 deg: True")


def expect_lab_ros_json(out: str) -> None:
    says(out, "POST /v1/tf: {'applied': 3, 'created': 0, 'reparented': []}")
    says(out, "frame_id: world, child_frame_id: tool")
    T = forward_kinematics(read(out, "q"))
    check(out, "translation", T[:3, 3])
    q = read(out, "rotation [x, y, z, w]")
    R = rodrigues(q[:3] if np.linalg.norm(q[:3]) > 0 else [0, 0, 1],
                  np.rad2deg(2 * np.arctan2(np.linalg.norm(q[:3]), q[3])))
    assert np.allclose(R, T[:3, :3], atol=1e-5), (R, T[:3, :3])


EXPECTATIONS = {
    "lab_stream_joint_states.py": expect_lab_stream_joint_states,
    "lab_project_marker.py": expect_lab_project_marker,
    "lab_backproject_pixel.py": expect_lab_backproject_pixel,
    "lab_check_calibration.py": expect_lab_check_calibration,
    "lab_ros_json.py": expect_lab_ros_json,
    "composed_change_of_frame.py": expect_composed_change_of_frame,
    "non_commutativity.py": expect_non_commutativity,
    "quaternion_rotation.py": expect_quaternion_rotation,
    "plane_change_of_frame.py": expect_plane_change_of_frame,
    "projection.py": expect_projection,
}


def test_every_example_has_expectations():
    scripts = {p.name for p in EXAMPLES.glob("*.py") if not p.name.startswith("_")}
    assert scripts == set(EXPECTATIONS), (
        f"examples without checks: {sorted(scripts - set(EXPECTATIONS))}; checks without "
        f"examples: {sorted(set(EXPECTATIONS) - scripts)}")


@pytest.mark.parametrize("name", sorted(EXPECTATIONS))
def test_example_runs_and_prints_expected_numbers(name):
    EXPECTATIONS[name](run(name))
