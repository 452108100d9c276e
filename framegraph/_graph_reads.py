"""The read-only methods of :class:`~framegraph.graph.FrameGraph` (a mixin): frames and
edges as records, histories, paths, loop checks and exports.

Each reads one state of the graph under the facade's state lock and builds its records
(:class:`~framegraph.records.FrameInfo`, :class:`~framegraph.records.EdgeInfo`) from the
topology's own ``info``; the exports delegate to :mod:`framegraph.serialize` and
:mod:`framegraph.consistency`. Kept apart so that the facade's class stays the core of
writes and lookups.
"""

from __future__ import annotations

import time as _time
from typing import Self

from .names import normalize_frame_name
from .records import EdgeInfo, FrameInfo
from .transform import Transform

__all__ = ["ReadMethods"]

_monotonic = _time.monotonic


class ReadMethods:
    """``frames``, ``edges``, ``samples``, ``path``, ``check_consistency`` and exports."""

    def frames(self) -> list[FrameInfo]:
        """Every frame, sorted by name."""
        with self._lock:
            frames = self._topo.frames
            return [self._frame_info(frames[n]) for n in sorted(frames)]

    # names and edge keys without building every FrameInfo/EdgeInfo under the lock, so the
    # service can page through a big graph (api/routers/_pages.py)
    def frame_names(self) -> list[str]:
        """Every frame name (unsorted), copied under the lock."""
        with self._lock:
            return list(self._topo.frames)

    def edge_keys(self) -> list[tuple[str, str]]:
        """Every edge as ``(parent, child)`` (unsorted), copied under the lock."""
        with self._lock:
            return list(self._topo.edges)

    def frame(self, name: str) -> FrameInfo:
        """One frame (:class:`FrameNotFoundError` if unknown)."""
        name = normalize_frame_name(name)
        with self._lock:
            self._require_frame(name)
            return self._frame_info(self._topo.frames[name])

    def edges(self) -> list[EdgeInfo]:
        """Every edge, sorted by ``(parent, child)``."""
        with self._lock:
            now = _monotonic()
            edges = self._topo.edges
            return [self._edge_info(edges[k], now) for k in sorted(edges)]

    def edge(self, parent: str, child: str) -> EdgeInfo:
        """One edge (:class:`EdgeNotFoundError` if there is none)."""
        parent, child = normalize_frame_name(parent, "parent"), normalize_frame_name(child, "child")
        with self._lock:
            return self._edge_info(self._require_edge(parent, child), _monotonic())

    def samples(self, parent: str, child: str) -> list[tuple[int, Transform]]:
        """The history of a dynamic edge: ``(stamp_ns, transform)`` per sample, oldest
        first (empty for a static edge or a cleared history)."""
        parent, child = normalize_frame_name(parent, "parent"), normalize_frame_name(child, "child")
        with self._lock:
            h = self._require_edge(parent, child).history
            return [] if h is None else [(s.stamp, s.transform) for s in h.live()]

    def _snapshot(self):
        """``(frames, edges, samples)`` of one state of the graph: FrameInfo and EdgeInfo
        lists sorted by name, and every dynamic edge's ``(stamp_ns, transform)`` list."""
        with self._lock:
            now = _monotonic()
            topo = self._topo
            frames = [self._frame_info(topo.frames[n]) for n in sorted(topo.frames)]
            edges = [self._edge_info(topo.edges[k], now) for k in sorted(topo.edges)]
            samples = {k: [(s.stamp, s.transform) for s in e.history.live()]
                       for k, e in topo.edges.items() if e.history is not None}
        return frames, edges, samples

    def stale_edges(self) -> list[EdgeInfo]:
        """Dynamic edges whose newest sample is older than their time-to-live."""
        return [e for e in self.edges() if e.stale]

    def path(self, target: str, source: str) -> list[str]:
        """The frames from ``target`` to ``source`` a lookup composes along (tree edges)."""
        target, source = self._pair(target, source)
        with self._lock:
            return list(self._resolver.hops(target, source)[0])

    def check_consistency(self, time=None):
        """One report per redundant edge; see :mod:`framegraph.consistency`."""
        from .consistency import check_consistency

        return check_consistency(self, time)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict:
        """JSON-safe snapshot (frames, kinds, roles, static values, histories)."""
        from .serialize import graph_to_dict

        return graph_to_dict(self)

    @classmethod
    def from_dict(cls, data: dict, **kwargs) -> Self:
        """Rebuild a graph from :meth:`to_dict` output, validated like ordinary writes: a
        snapshot they would refuse raises, naming the frame or edge, and builds nothing."""
        from .serialize import graph_from_dict

        return graph_from_dict(data, cls, **kwargs)

    def to_node_link(self) -> dict:
        """networkx-style node-link JSON of the frames and edges."""
        from .serialize import graph_to_node_link

        return graph_to_node_link(self)

    def to_dot(self) -> str:
        """Graphviz DOT text (no Graphviz needed); redundant edges dashed."""
        from .serialize import graph_to_dot

        return graph_to_dot(self)
