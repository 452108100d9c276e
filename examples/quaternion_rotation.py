"""Rotating a point with a quaternion and with Rodrigues' matrix (course notes, G and N).

For a rotation of theta about the unit axis n:

* ``q = [sin(theta/2) n, cos(theta/2)]`` (printed ``[x, y, z, w]``, scalar last);
* ``N' = q N q^-1`` with ``N`` read as the pure quaternion ``[N, 0]``;
* ``R = cos(theta) I + (1 - cos(theta)) n n^T + sin(theta) [n]x``       (form="outer")
  ``  = I + sin(theta) [n]x + (1 - cos(theta)) [n]x^2``                 (form="skew");
* ``q^n`` is the rotation by ``n theta`` about the same axis.

Run: ``.venv/bin/python examples/quaternion_rotation.py``
"""

import numpy as np

import framegraph as fg


def show(name, value):
    value = np.round(np.asarray(value, dtype=float), 9) + 0.0      # no "-0.000000"
    text = np.array2string(value, precision=6, floatmode="fixed", separator=", ",
                           prefix=f"{name} = ")
    print(f"{name} = {text}")


axis = np.array([1.0, 2.0, 2.0]) / 3.0
theta = 50.0                                  # degrees
N = np.array([0.5, -1.0, 2.0])

q = fg.Quaternion.from_axis_angle(axis, theta, degrees=True)
print(f"q = {q}")
show("q [x, y, z, w]", q.as_array())
print(f"q on the wire: {q.as_dict()}")

by_conjugation = q.rotate_by_conjugation(N)   # the notes' literal q [N, 0] q^-1
fast = q.rotate(N)                            # v + 2w (u x v) + 2 u x (u x v)
R_outer = fg.matrix_from_axis_angle(axis, theta, degrees=True, form="outer")
R_skew = fg.matrix_from_axis_angle(axis, theta, degrees=True, form="skew")
R_quat = fg.matrix_from_quat(q.as_array())    # I + 2w[v]x + 2[v]x^2

show("N", N)
show("q N q^-1", by_conjugation)
show("Quaternion.rotate", fast)
show("R_outer N", R_outer @ N)
show("R_skew N", R_skew @ N)
show("R(q) N", R_quat @ N)
results = [fast, R_outer @ N, R_skew @ N, R_quat @ N]
print(f"all agree: {all(np.allclose(r, by_conjugation, rtol=0, atol=1e-12) for r in results)}")

# -q is the same rotation (the double cover)
print(f"-q rotates the same: {np.allclose((-q).rotate(N), fast, rtol=0, atol=1e-12)}")

# q^n = rotation by n theta
n = 3
q_n = q ** n
q_ntheta = fg.Quaternion.from_axis_angle(axis, n * theta, degrees=True)
show("q^3 [x, y, z, w]", q_n.as_array())
show("q(3 theta) [x, y, z, w]", q_ntheta.as_array())
show("q^3 N", q_n.rotate(N))
show("q q q N", q.rotate(q.rotate(q.rotate(N))))
print(f"q ** 3 == q * q * q: {(q * q * q).isclose(q_n)}")
print(f"q^3 is the rotation by 3 theta: {q_n.isclose(q_ntheta)}")
