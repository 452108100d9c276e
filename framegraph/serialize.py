"""Snapshots and exports of a :class:`~framegraph.graph.FrameGraph`.

``graph_to_dict`` / ``graph_from_dict`` round-trip exactly (floats are written with
``repr``-precision by any JSON encoder): frames with kinds and descriptions, static edge
values, and the full history of dynamic edges with their time-to-live. The node-link
form is networkx's; the DOT text needs no Graphviz to produce.
"""

from __future__ import annotations

import re

import networkx as nx

from ._validation import as_scalar
from .errors import FrameGraphError, InvalidInputError
from .graph import _frame_kind
from .names import normalize_frame_name
from .transform import Transform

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
    """Rebuild a graph from :func:`graph_to_dict` output, through the validating writes.

    Frames go through ``add_frame``'s checks (names, kinds), edges through
    ``set_transforms``' (names, transform kinds, the image and projection rules, stamps,
    ttl), so a snapshot an ordinary write would refuse is refused here, with an error
    naming the frame or edge, and nothing is built. A ``journal`` in ``kwargs`` is
    attached to the finished graph; the snapshot itself is not written to it.
    """
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InvalidInputError(f"not a framegraph snapshot (expected format {FORMAT!r}, got "
                                f"{data.get('format') if isinstance(data, dict) else data!r})",
                                field="format")
    for key in ("cache_duration", "max_samples", "default_ttl"):
        kwargs.setdefault(key, data.get(key))
    if kwargs["default_ttl"] is None:
        kwargs.pop("default_ttl")
    journal = kwargs.pop("journal", None)
    graph = cls(**kwargs)
    try:
        frames = [_frame_spec(f) for f in data["frames"]]
        items = [item for e in data["edges"] for item in _edge_items(e)]
    except (KeyError, TypeError, AttributeError) as exc:
        raise InvalidInputError(f"malformed framegraph snapshot: {exc!r}",
                                field="snapshot") from None
    except FrameGraphError as exc:
        raise _refused(exc) from None
    try:
        graph._add_frames(frames)
        graph.set_transforms(items)
    except FrameGraphError as exc:
        raise _refused(exc) from None
    graph.journal = journal
    return graph


_BATCH_ITEM = re.compile(r"^transforms\[\d+\] \(([^ ()]+) -> ([^ ()]+)\): ")


def _refused(exc: FrameGraphError) -> FrameGraphError:
    # set_transforms names an edge by its index in the batch of every sample: name it by
    # its frames instead
    message = _BATCH_ITEM.sub(r"edge '\1' -> '\2': ", exc.message)
    return type(exc)(f"snapshot refused: {message}", **exc.details)


def _frame_spec(f: dict) -> tuple:
    """``(name, kind, description)`` of one snapshot frame, errors naming the frame."""
    name, kind, description = f["name"], f["kind"], f.get("description")
    try:
        normalize_frame_name(name)
        _frame_kind(kind)
    except FrameGraphError as exc:
        raise type(exc)(f"frame {name!r}: {exc.message}", **{"frame": name, **exc.details}
                        ) from None
    return name, kind, description


def _edge_items(e: dict) -> list[dict]:
    """The ``set_transforms`` items of one snapshot edge (its static value, or each of its
    samples in order), with names and transforms checked and errors naming the edge."""
    parent, child = e["parent"], e["child"]
    try:
        parent = normalize_frame_name(parent, "parent")
        child = normalize_frame_name(child, "child")
        if e["static"]:
            return [{"parent": parent, "child": child,
                     "transform": Transform.from_dict(e["transform"])}]
        ttl = e.get("ttl")
        if ttl is not None:
            ttl = as_scalar(ttl, "ttl", positive=True)
        return [{"parent": parent, "child": child, "transform": Transform.from_dict(s),
                 "stamp": _stamp(s), "ttl": ttl} for s in e["samples"]]
    except FrameGraphError as exc:
        raise type(exc)(f"edge {parent!r} -> {child!r}: {exc.message}",
                        **{"parent": parent, "child": child, **exc.details}) from None


def _stamp(sample: dict) -> float:
    if "stamp" not in sample:
        raise InvalidInputError("a sample has no stamp", field="stamp")
    return as_scalar(sample["stamp"], "stamp")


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
