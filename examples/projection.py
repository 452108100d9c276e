"""Projecting 3D points with a 3x4 matrix ``[A | b]`` (course notes, section M).

    [u, v, s]^T = [A | b] [x, y, z, 1]^T,     pixel = (u / s, v / s).

A pinhole camera is ``[K | 0]`` (``Transform.from_intrinsics``); composed with a pose
``T_cam_world`` it is the general ``K [R | t]``. Any 3x4 matrix can be given to
``Transform(matrix)``; it is perspective when ``det A != 0``.

Run: ``.venv/bin/python examples/projection.py``
"""

import numpy as np

import framegraph as fg


def show(name, value):
    value = np.round(np.asarray(value, dtype=float), 9) + 0.0      # no "-0.000000"
    text = np.array2string(value, precision=6, floatmode="fixed", separator=", ",
                           prefix=f"{name} = ")
    print(f"{name} = {text}")


# 1. a pinhole camera, point given in the camera frame (+z is the optical axis)
P_img_cam = fg.Transform.from_intrinsics(fx=800.0, fy=820.0, cx=320.0, cy=240.0)
print(f"kind: {P_img_cam.kind}, perspective: {P_img_cam.is_perspective}")
p_cam = np.array([0.2, -0.1, 2.0])
show("[u, v, s]", P_img_cam.apply(p_cam))
pixel, depth = P_img_cam.project(p_cam)
show("pixel (u/s, v/s)", pixel)
show("depth s", depth)

# 2. the same camera seen from a world frame: K [R | t] = P_img_cam @ T_cam_world
T_cam_world = fg.Transform.from_rpy([-90, 0, -90], translation=[0.1, 0.2, 0.5],
                                    degrees=True)
P_img_world = P_img_cam @ T_cam_world
show("K [R | t]", P_img_world.matrix)
p_world = T_cam_world.inverse().apply(p_cam)  # the same point, in world coordinates
show("p_world", p_world)
show("pixel from world", P_img_world.project(p_world)[0])

# 3. a general 3x4 matrix [A | b]
M = np.array([[2.0, 0.5, 0.1, 1.0],
              [0.0, 1.5, -0.3, 2.0],
              [0.1, 0.2, 1.0, 4.0]])
P = fg.Transform(M)
print(f"general: kind {P.kind}, det A = {np.linalg.det(M[:, :3]):.6f}, "
      f"perspective: {P.is_perspective}")
points = np.array([[1.0, 2.0, 3.0], [-1.0, 0.5, 2.0]])
show("[u, v, s] rows", P.apply(points))
pix, s = P.project(points)
show("pixels", pix)
show("s", s)
