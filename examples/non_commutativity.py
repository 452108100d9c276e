"""The order of rotations matters (course notes, section L).

``R_x(90) R_y(90)`` and ``R_y(90) R_x(90)`` are different rotations: the matrix product
is not commutative. The same holds for the Hamilton product of their quaternions.

Run: ``.venv/bin/python examples/non_commutativity.py``
"""

import numpy as np

import framegraph as fg


def show(name, value):
    value = np.round(np.asarray(value, dtype=float), 9) + 0.0      # no "-0.000000"
    text = np.array2string(value, precision=6, floatmode="fixed", separator=", ",
                           prefix=f"{name} = ")
    print(f"{name} = {text}")


Rx = fg.rot_x(90, degrees=True)
Ry = fg.rot_y(90, degrees=True)

xy = Rx @ Ry
yx = Ry @ Rx
show("Rx(90) Ry(90)", xy)
show("Ry(90) Rx(90)", yx)
print(f"commute: {np.allclose(xy, yx)}")

# where each product sends the x axis
e_x = np.array([1.0, 0.0, 0.0])
show("Rx Ry e_x", xy @ e_x)
show("Ry Rx e_x", yx @ e_x)

# the same with transforms and with quaternions (R(p q) = R(p) R(q))
T_xy = fg.Transform.from_rotation_matrix(Rx) @ fg.Transform.from_rotation_matrix(Ry)
print(f"Transform product matches matrix product: {np.allclose(T_xy.rotation, xy)}")
q_x = fg.quat_from_axis_angle([1, 0, 0], 90, degrees=True)
q_y = fg.quat_from_axis_angle([0, 1, 0], 90, degrees=True)
show("q_x q_y [x, y, z, w]", fg.quat_multiply(q_x, q_y))
show("q_y q_x [x, y, z, w]", fg.quat_multiply(q_y, q_x))
print(f"R(q_x q_y) == Rx Ry: {np.allclose(fg.matrix_from_quat(fg.quat_multiply(q_x, q_y)), xy)}")
