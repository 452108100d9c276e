"""Snapshots and exports of a :class:`~framegraph.graph.FrameGraph`.

``graph_to_dict`` / ``graph_from_dict`` round-trip exactly (floats are written with
``repr``-precision by any JSON encoder; stamps as integer nanoseconds): frames with kinds
and descriptions, edges with their roles, static edge values, and the full history of
dynamic edges with their time-to-live. The node-link form is networkx's; the DOT text
needs no Graphviz to produce (dynamic and redundant edges dashed, redundant ones
grey).
"""

from __future__ import annotations

import re

from ._validation import as_scalar
from .errors import FrameGraphError, InvalidInputError
from .names import normalize_frame_name
from .records import frame_kind as _frame_kind
from .stamps import to_ns
from .transform import Transform

__all__ = ["graph_to_dict", "graph_from_dict", "graph_to_node_link", "graph_to_dot",
           "NODE_LINK_HEAD", "node_link_node", "node_link_edge", "dot_text", "dot_node",
           "dot_edge"]

FORMAT = "framegraph/2"
_FORMATS = ("framegraph/1", FORMAT)  # /1: float-second stamps, no roles


def graph_to_dict(graph) -> dict:
    frames, edges, samples = graph._snapshot()
    out_edges = []
    for e in edges:
        item = {"parent": e.parent, "child": e.child, "role": e.role.value}
        if e.static:
            item.update(static=True, transform=e.transform.to_dict())
        else:
            item.update(static=False, ttl=e.ttl, samples=[
                {"stamp_ns": ns, "stamp": ns / 1e9, **T.to_dict()}
                for ns, T in samples[(e.parent, e.child)]])
        out_edges.append(item)
    return {"format": FORMAT, "cache_duration": graph.cache_duration,
            "max_samples": graph.max_samples, "default_ttl": graph.default_ttl,
            "frames": [{"name": f.name, "kind": str(f.kind), "description": f.description}
                       for f in frames],
            "edges": out_edges}


def graph_from_dict(data: dict, cls, **kwargs):
    """Rebuild a graph from :func:`graph_to_dict` output, through the validating writes.

    Frames go through ``add_frame``'s checks (names, kinds), edges through
    ``set_transforms``' (names, transform kinds, roles, the tree and image rules, stamps,
    ttl), so a snapshot an ordinary write would refuse is refused here, with an error
    naming the frame or edge, and nothing is built. A ``journal`` in ``kwargs`` is
    attached to the finished graph; the snapshot itself is not written to it.
    """
    if not isinstance(data, dict) or data.get("format") not in _FORMATS:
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
        role = e.get("role")
        if e["static"]:
            return [{"parent": parent, "child": child, "role": role,
                     "transform": Transform.from_dict(e["transform"])}]
        ttl = e.get("ttl")
        if ttl is not None:
            ttl = as_scalar(ttl, "ttl", positive=True)
        return [{"parent": parent, "child": child, "transform": Transform.from_dict(s),
                 "stamp_ns": _stamp_ns(s), "ttl": ttl, "role": role} for s in e["samples"]]
    except FrameGraphError as exc:
        raise type(exc)(f"edge {parent!r} -> {child!r}: {exc.message}",
                        **{"parent": parent, "child": child, **exc.details}) from None


def _stamp_ns(sample: dict) -> int:
    if sample.get("stamp_ns") is not None:
        ns = sample["stamp_ns"]
        if isinstance(ns, bool) or not isinstance(ns, int):
            raise InvalidInputError(f"stamp_ns must be an integer; got {ns!r}", field="stamp_ns")
        return ns
    if "stamp" not in sample:
        raise InvalidInputError("a sample has no stamp", field="stamp")
    return to_ns(as_scalar(sample["stamp"], "stamp"))


def graph_to_node_link(graph) -> dict:
    """networkx's node-link JSON (``nodes``, ``edges``) of the frames and edges."""
    frames, edges, _ = graph._snapshot()
    return {**NODE_LINK_HEAD, "nodes": [node_link_node(f) for f in frames],
            "edges": [node_link_edge(e) for e in edges]}


NODE_LINK_HEAD = {"directed": True, "multigraph": False, "graph": {}}


def node_link_node(f) -> dict:
    """One frame (a :class:`~framegraph.records.FrameInfo`) as a node-link node."""
    return {"id": f.name, "kind": str(f.kind), "description": f.description, "parent": f.parent}


def node_link_edge(e) -> dict:
    """One edge (an :class:`~framegraph.records.EdgeInfo`) as a node-link edge."""
    return {"source": e.parent, "target": e.child, "role": e.role.value, "static": e.static,
            "kind": None if e.transform is None else e.transform.kind.value,
            "matrix": None if e.transform is None else e.transform.matrix.tolist()}


def _q(name: str) -> str:
    return '"' + name.replace("\\", "\\\\").replace('"', '\\"') + '"'


def graph_to_dot(graph) -> str:
    """Graphviz DOT text of the frames and edges (redundant edges dashed, grey)."""
    frames, edges, _ = graph._snapshot()
    return dot_text([dot_node(f) for f in frames] + [dot_edge(e) for e in edges])


def dot_text(lines: list[str]) -> str:
    """The DOT document around node and edge ``lines`` (:func:`dot_node`, :func:`dot_edge`)."""
    return "\n".join(["digraph framegraph {", "  rankdir=TB;", *lines, "}"]) + "\n"


def dot_node(f) -> str:
    """One frame's DOT line."""
    shape = "box" if str(f.kind) == "image" else "ellipse"
    return f"  {_q(f.name)} [shape={shape}];"


def dot_edge(e) -> str:
    """One edge's DOT line."""
    kind = "cleared" if e.transform is None else e.transform.kind.value
    label = kind + ("" if e.static else f", dynamic ({e.samples} samples)")
    style = "solid" if e.static else "dashed"
    extra = ""
    if e.role.value == "redundant":
        label += ", redundant"
        style, extra = "dashed", ", color=gray40, constraint=false"
    return f"  {_q(e.parent)} -> {_q(e.child)} [label={_q(label)}, style={style}{extra}];"
