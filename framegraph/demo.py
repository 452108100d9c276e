"""The course notes' example frames, for ``framegraph serve --demo`` and ``framegraph demo``.

Section F.3: ``^A N = ^A T(0, t_y, t_z) ^B R_x(90) ^C R_y(90) ^D R_z(90) ^E N``, here with
``t_y = 2`` and ``t_z = 1``; plus a table, a camera calibrated to it, and the camera's
image, so that projection and back-projection can be tried at once.
"""

from __future__ import annotations

import numpy as np

from .graph import FrameGraph
from .transform import Transform

__all__ = ["demo_edges", "load_demo", "worked_example"]

T_Y, T_Z = 2.0, 1.0


def demo_edges() -> list[tuple[str, str, Transform]]:
    """``(parent, child, T_parent_child)`` of the demo graph."""
    return [
        ("A", "B", Transform.from_translation([0.0, T_Y, T_Z])),
        ("B", "C", Transform.from_axis_angle([1, 0, 0], 90, degrees=True)),
        ("C", "D", Transform.from_axis_angle([0, 1, 0], 90, degrees=True)),
        ("D", "E", Transform.from_axis_angle([0, 0, 1], 90, degrees=True)),
        ("A", "table", Transform.from_translation([1.0, 0.0, 0.0])),
        # a camera 1.5 above the table looking straight down (its +z is the table's -z)
        ("table", "camera", Transform.from_rpy([180, 0, 0], [0.0, 0.0, 1.5], degrees=True)),
        ("image", "camera", Transform.from_intrinsics(500.0, 500.0, 320.0, 240.0)),
    ]


def load_demo(graph: FrameGraph) -> FrameGraph:
    """Add the demo frames to ``graph`` (one atomic batch) and return it."""
    graph.set_transforms(demo_edges())
    return graph


def worked_example() -> str:
    """The notes' worked example as text: ``T_A_E``, a point of E in A, and back."""
    g = load_demo(FrameGraph())
    res = g.lookup("A", "E")
    p_e = np.array([1.0, 0.0, 0.0])
    p_a = res.transform.apply(p_e)
    back = g.transform_points("E", "A", p_a)
    lines = [
        "Course notes, section F.3: ^A_E T = T(0, t_y, t_z) R_x(90) R_y(90) R_z(90), "
        f"t_y = {T_Y:g}, t_z = {T_Z:g}",
        f"path: {' -> '.join(res.path)}",
        "^A_E T =",
        np.array2string(np.round(res.matrix, 12) + 0.0, precision=6, suppress_small=True),
        f"^E N = {p_e.tolist()}  ->  ^A N = {np.round(p_a, 12).tolist()}",
        f"and back: ^E N = ^A_E T^-1 ^A N = {np.round(back, 12).tolist()}",
    ]
    return "\n".join(lines)
