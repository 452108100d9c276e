"""Loop consistency: how well each redundant edge agrees with the tree.

A redundant edge ``P -> C`` (a hand-eye calibration, a second calibration of a camera)
measures a relation the tree already holds: the tree path from ``P`` to ``C``. Its loop
``C -> ... -> P -> C`` (up the tree, then back along the redundant edge) composes to

    T_res = T_C_P(tree) @ T_P_C(redundant)

which is the identity when they agree: the pose of ``C`` according to the redundant
edge, seen from its pose according to the tree. The residual is reported as a
translation error (``|t_res|``, in the frames' units) and a rotation error (the angle
of ``R_res``, in degrees), at the latest time every dynamic edge of the loop has data
for, or at a given time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._evaluate import build_plan, evaluate
from .errors import FrameGraphError
from .quaternion import _axis_angle, _from_matrix
from .records import EdgeRole
from .rotations import nearest_rotation
from .stamps import seconds_or_none, to_ns

__all__ = ["LoopReport", "check_consistency", "check_loops", "redundant_edge_keys"]


@dataclass(frozen=True)
class LoopReport:
    """The loop of one redundant edge: the edge, the tree path that closes it, the
    residual.

    ``frames``: the loop's frames ``(C, ..., P)`` (``C`` again implicitly);
    ``tree_path``: the tree path from ``P`` to ``C``. ``error`` is set (and the
    residuals are None) when the loop could not be composed (no tree path, no common
    time).
    """

    parent: str
    child: str
    frames: tuple[str, ...]
    tree_path: tuple[str, ...] | None
    translation_error: float | None
    rotation_error_deg: float | None
    matrix_error: float | None
    time_ns: int | None
    error: str | None = None

    @property
    def edge(self) -> tuple[str, str]:
        return (self.parent, self.child)

    @property
    def time(self) -> float | None:
        return seconds_or_none(self.time_ns)

    def to_dict(self) -> dict:
        return {"parent": self.parent, "child": self.child, "role": "redundant",
                "frames": list(self.frames),
                "tree_path": None if self.tree_path is None else list(self.tree_path),
                "translation_error": self.translation_error,
                "rotation_error_deg": self.rotation_error_deg,
                "matrix_error": self.matrix_error, "time": self.time, "time_ns": self.time_ns,
                "error": self.error}


def check_consistency(graph, time=None) -> list[LoopReport]:
    """One :class:`LoopReport` per redundant edge of ``graph``, sorted by edge (one state
    of the graph: the lock is held throughout)."""
    t = None if time is None else to_ns(time, "time")
    with graph._lock:
        edges = sorted(graph._topo.redundant_edges(), key=lambda e: (e.parent, e.child))
        return [_report(graph, e, t) for e in edges]


def redundant_edge_keys(graph) -> list[tuple[str, str]]:
    """Every redundant edge as ``(parent, child)`` (unsorted), copied under the lock."""
    with graph._lock:
        return [(e.parent, e.child) for e in graph._topo.redundant_edges()]


def check_loops(graph, keys, time=None) -> list[LoopReport]:
    """The reports of the redundant edges ``keys``, in their order, taking the lock once
    per edge (so a long report never holds every lookup); an edge removed, or no longer
    redundant, since the keys were read is left out."""
    t = None if time is None else to_ns(time, "time")
    reports = []
    for key in keys:
        with graph._lock:
            e = graph._topo.edges.get(tuple(key))
            if e is not None and e.role is not EdgeRole.TREE:
                reports.append(_report(graph, e, t))
    return reports


def _report(graph, e, t: int | None) -> LoopReport:
    """The loop report of redundant edge ``e`` (the caller holds the lock)."""
    resolver = graph._resolver
    P, C = e.parent, e.child
    try:
        path, hops = resolver.hops(C, P)
    except FrameGraphError as exc:
        return LoopReport(P, C, (C, P), None, None, None, None, t, exc.message)
    tree_path = tuple(reversed(path))
    try:
        plan = build_plan((*path, C), [*hops, (e, False)])  # not cached
        if plan.matrix is not None:
            m, used = plan.matrix, None
        else:
            m, _, used = evaluate(plan, t, graph.default_ttl)
    except FrameGraphError as exc:
        return LoopReport(P, C, path, tree_path, None, None, None, t, exc.message)
    if not np.isfinite(m).all():
        return LoopReport(P, C, path, tree_path, None, None, None, used,
                          "the composed loop overflows float64")
    R = nearest_rotation(m[:3, :3])
    _, angle = _axis_angle(_from_matrix(R))
    return LoopReport(P, C, path, tree_path, float(np.linalg.norm(m[:3, 3])),
                      float(np.rad2deg(angle)), float(np.max(np.abs(m - np.eye(4)))), used)
