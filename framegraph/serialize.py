"""Snapshots and exports of a :class:`~framegraph.graph.FrameGraph`.

``graph_to_dict`` / ``graph_from_dict`` round-trip exactly (floats are written with
``repr``-precision by any JSON encoder): frames with kinds and descriptions, static edge
values, and the full history of dynamic edges with their time-to-live. The node-link
form is networkx's; the DOT text needs no Graphviz to produce.
"""

from __future__ import annotations

import networkx as nx

from .changes import AddFrame, SetEdge
from .errors import InvalidInputError

__all__ = ["graph_to_dict", "graph_from_dict", "graph_to_node_link", "graph_to_dot"]

FORMAT = "framegraph/1"


def graph_to_dict(graph) -> dict:
    with graph._lock:
        g = graph._g
        frames = [{"name": n, "kind": str(d["kind"]), "description": d.get("description")}
                  for n, d in sorted(g.nodes(data=True))]
        edges = []
        for p, c in sorted(g.edges()):
            e = g.edges[p, c]["edge"]
            item = {"parent": p, "child": c}
            if e.static is not None:
                item.update(static=True, transform=e.static.to_dict())
            else:
                item.update(static=False, ttl=e.ttl, samples=[
                    {"stamp": s.stamp, **s.transform.to_dict()} for s in e.history.samples])
            edges.append(item)
    return {"format": FORMAT, "cache_duration": graph.cache_duration,
            "max_samples": graph.max_samples, "default_ttl": graph.default_ttl,
            "frames": frames, "edges": edges}


def graph_from_dict(data: dict, cls, **kwargs):
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InvalidInputError(f"not a framegraph snapshot (expected format {FORMAT!r}, got "
                                f"{data.get('format') if isinstance(data, dict) else data!r})",
                                field="format")
    for key in ("cache_duration", "max_samples", "default_ttl"):
        kwargs.setdefault(key, data.get(key))
    if kwargs["default_ttl"] is None:
        kwargs.pop("default_ttl")
    graph = cls(**kwargs)
    changes = []
    try:
        for f in data["frames"]:
            changes.append(AddFrame(f["name"], f["kind"], f.get("description")))
        from .transform import Transform

        for e in data["edges"]:
            if e["static"]:
                T = Transform.from_dict(e["transform"])
                changes.append(SetEdge(e["parent"], e["child"], T.matrix, T.kind.value))
            else:
                for s in e["samples"]:
                    T = Transform.from_dict(s)
                    changes.append(SetEdge(e["parent"], e["child"], T.matrix, T.kind.value,
                                           float(s["stamp"]), e.get("ttl")))
    except (KeyError, TypeError) as exc:
        raise InvalidInputError(f"malformed framegraph snapshot: {exc!r}",
                                field="snapshot") from None
    graph.apply_changes(changes)
    return graph


def graph_to_node_link(graph) -> dict:
    with graph._lock:
        h = nx.DiGraph()
        for n, d in graph._g.nodes(data=True):
            h.add_node(n, kind=str(d["kind"]), description=d.get("description"))
        for p, c, d in graph._g.edges(data=True):
            e = d["edge"]
            T = e.value()
            h.add_edge(p, c, static=e.static is not None, kind=T.kind.value,
                       matrix=T.matrix.tolist())
    return nx.node_link_data(h, edges="edges")


def _q(name: str) -> str:
    return '"' + name.replace("\\", "\\\\").replace('"', '\\"') + '"'


def graph_to_dot(graph) -> str:
    lines = ["digraph framegraph {", "  rankdir=TB;"]
    with graph._lock:
        for n, d in sorted(graph._g.nodes(data=True)):
            shape = "box" if str(d["kind"]) == "image" else "ellipse"
            lines.append(f"  {_q(n)} [shape={shape}];")
        for p, c, d in sorted(graph._g.edges(data=True), key=lambda x: x[:2]):
            e = d["edge"]
            label = e.value().kind.value + ("" if e.static is not None
                                            else f", dynamic ({len(e.history)} samples)")
            style = "solid" if e.static is not None else "dashed"
            lines.append(f"  {_q(p)} -> {_q(c)} [label={_q(label)}, style={style}];")
    lines.append("}")
    return "\n".join(lines) + "\n"
