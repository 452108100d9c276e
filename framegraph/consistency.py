"""Loop consistency: how well redundant calibrations agree (tf2 forbids loops; we report).

For a graph with loops (a camera calibrated to both the robot and the table), every
independent loop of a cycle basis is composed all the way round, ``T_a_a = T_a_b T_b_c
... T_z_a``, which is the identity when the calibrations agree. The residual is reported
as a translation error (the length of its translation, in the frames' units) and a
rotation error (the angle of its rotation, in degrees).
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np

from ._plan import build_plan, evaluate
from .errors import FrameGraphError
from .quaternion import _axis_angle, _from_matrix
from .rotations import nearest_rotation

__all__ = ["LoopReport", "check_consistency"]


@dataclass(frozen=True)
class LoopReport:
    """One independent loop: its frames (first repeated implicitly) and its residual.

    ``error`` is set (and the residuals are None) when the loop could not be composed,
    e.g. dynamic edges without a common time.
    """

    frames: tuple[str, ...]
    translation_error: float | None
    rotation_error_deg: float | None
    matrix_error: float | None
    time: float | None
    error: str | None = None

    def to_dict(self) -> dict:
        return {"frames": list(self.frames), "translation_error": self.translation_error,
                "rotation_error_deg": self.rotation_error_deg,
                "matrix_error": self.matrix_error, "time": self.time, "error": self.error}


def _canonical_cycle(cycle: list[str]) -> tuple[str, ...]:
    i = cycle.index(min(cycle))
    c = cycle[i:] + cycle[:i]
    if len(c) > 2 and c[-1] < c[1]:
        c = [c[0]] + c[1:][::-1]
    return tuple(c)


def _loops(graph) -> list[tuple[str, ...]]:
    g = graph._g
    spatial = [n for n, d in g.nodes(data=True) if d["kind"] == "spatial"]
    und = nx.Graph(g.subgraph(spatial).to_undirected())
    loops = {_canonical_cycle(c) for c in nx.cycle_basis(und)}
    for a, b in g.edges():  # two-way edges a -> b and b -> a are a loop of two
        if a < b and g.has_edge(b, a):
            loops.add((a, b))
    return sorted(loops, key=lambda c: (len(c), c))


def check_consistency(graph, time: float | None = None) -> list[LoopReport]:
    """One :class:`LoopReport` per independent loop of ``graph``, shortest loops first."""
    reports = []
    with graph._lock:
        for cycle in _loops(graph):
            path = cycle + (cycle[0],)
            try:
                plan = build_plan(graph._g._succ, path)  # not cached
                if plan.matrix is not None:
                    m, used = plan.matrix, None
                else:
                    m, _, used = evaluate(plan, time, graph.default_ttl)
            except FrameGraphError as exc:
                reports.append(LoopReport(cycle, None, None, None, time, exc.message))
                continue
            if not np.isfinite(m).all():
                reports.append(LoopReport(cycle, None, None, None, used,
                                          "the composed loop overflows float64"))
                continue
            R = nearest_rotation(m[:3, :3])
            _, angle = _axis_angle(_from_matrix(R))
            reports.append(LoopReport(
                cycle, float(np.linalg.norm(m[:3, 3])), float(np.rad2deg(angle)),
                float(np.max(np.abs(m - np.eye(4)))), used))
    return reports
