"""Change of frame of a plane (course notes, section I).

A plane ``n . x + d = 0`` in frame B, with ``^A N = R ^B N + t``, is in frame A

    n' = R n,      d' = d - n'^T t   (= d - n^T R^T t).

``Transform.apply_planes`` does this for rows ``[nx, ny, nz, d]``.

Run: ``.venv/bin/python examples/plane_change_of_frame.py``
"""

import numpy as np

import framegraph as fg


def show(name, value):
    value = np.round(np.asarray(value, dtype=float), 9) + 0.0      # no "-0.000000"
    text = np.array2string(value, precision=6, floatmode="fixed", separator=", ",
                           prefix=f"{name} = ")
    print(f"{name} = {text}")


T_a_b = fg.Transform.from_rpy([30, 45, 60], translation=[1.0, -2.0, 0.5], degrees=True)
R, t = T_a_b.rotation, T_a_b.translation

n_b = np.array([1.0, 2.0, 2.0]) / 3.0         # unit normal
d_b = -1.0
plane_b = np.array([*n_b, d_b])
plane_a = T_a_b.apply_planes(plane_b)
show("plane_b [n, d]", plane_b)
show("plane_a [n', d']", plane_a)

n_a = R @ n_b                                 # by hand, the notes' formula
show("n' = R n", n_a)
show("d' = d - n'.t", d_b - n_a @ t)

# a point of the plane in B (the foot of the normal plus an in-plane offset)
x_b = -d_b * n_b + np.array([2.0, -1.0, 0.0])
x_a = T_a_b.apply(x_b)
show("n.x_b + d", n_b @ x_b + d_b)
show("n'.x_a + d'", plane_a[:3] @ x_a + plane_a[3])

# a point off the plane keeps its signed distance (a rigid transform preserves it)
y_b = x_b + 0.75 * n_b
show("distance in B", n_b @ y_b + d_b)
show("distance in A", plane_a[:3] @ T_a_b.apply(y_b) + plane_a[3])
