"""Composed change of frame (course notes, section F-3).

    ^A N = ^A T(0, t_y, t_z)  ^B R_x(90)  ^C R_y(90)  ^D R_z(90)  ^E N

Each factor is one edge ``T_parent_child`` of the chain A -> B -> C -> D -> E, and the
product is read left to right (post-multiplication: every rotation is about an axis
of the frame reached so far). The inverse runs the chain backwards,

    ^E N = R_z^-1 R_y^-1 R_x^-1 T^-1 ^A N,

and equals ``T_a_e.inverse()`` (closed form ``[R^T, -R^T t]`` for a rigid transform).

Run: ``.venv/bin/python examples/composed_change_of_frame.py``
"""

import numpy as np

import framegraph as fg


def show(name, value):
    value = np.round(np.asarray(value, dtype=float), 9) + 0.0      # no "-0.000000"
    text = np.array2string(value, precision=6, floatmode="fixed", separator=", ",
                           prefix=f"{name} = ")
    print(f"{name} = {text}")


t_y, t_z = 2.0, 1.0
T_a_b = fg.Transform.from_translation([0.0, t_y, t_z])
T_b_c = fg.Transform.from_rotation_matrix(fg.rot_x(90, degrees=True))
T_c_d = fg.Transform.from_rotation_matrix(fg.rot_y(90, degrees=True))
T_d_e = fg.Transform.from_rotation_matrix(fg.rot_z(90, degrees=True))

T_a_e = T_a_b @ T_b_c @ T_c_d @ T_d_e          # inner frame names cancel
print(f"T_a_e kind: {T_a_e.kind}")
show("T_a_e", T_a_e.matrix)

N_e = np.array([1.0, 2.0, 3.0])
N_a = T_a_e.apply(N_e)
show("N_e", N_e)
show("N_a", N_a)

# the notes' inverse: the product of the inverses in reverse order
T_e_a_chain = T_d_e.inverse() @ T_c_d.inverse() @ T_b_c.inverse() @ T_a_b.inverse()
T_e_a = T_a_e.inverse()
show("N_e via product of inverses", T_e_a_chain.apply(N_a))
show("N_e via Transform.inverse()", T_e_a.apply(N_a))
show("T_e_a", T_e_a.matrix)

# closed form of section H: [R^T, -R^T t]
R, t = T_a_e.rotation, T_a_e.translation
show("-R^T t", -R.T @ t)
print(f"inverses agree: {T_e_a_chain.isclose(T_e_a)}")
print(f"round trip exact: {np.allclose(T_e_a.apply(N_a), N_e, rtol=0, atol=1e-12)}")
