"""Paths between frames: the tree walk, the breadth-first search, and why none exists.

Functions of the graph's networkx ``DiGraph`` (its adjacency dicts, read directly: no
view objects per step). While every frame has at most one parent the path between two
frames is unique and :func:`tree_path` finds it by climbing to the common ancestor;
otherwise :func:`bfs_path` takes the fewest edges, with a lexicographic tie-break.
:class:`~framegraph.graph.FrameGraph` caches what they find.
"""

from __future__ import annotations

from collections import deque

import networkx as nx

from .errors import NoPathError

__all__ = ["bfs_path", "no_path", "tree_fill", "tree_path"]


def tree_path(g: nx.DiGraph, info: dict, target: str, source: str, images: bool = True,
              projections: int = 0):
    """The path from ``target`` to ``source`` while every frame has <= 1 parent.

    Climbs from the deeper end to the other's depth, then from both ends together to
    their common ancestor, with ``info`` caching ``(parent, depth)`` per frame (see
    :func:`tree_fill`). None leaves the search to :func:`bfs_path` (a cycle of parents,
    or, when ``images``, an image frame on the way). Frames in separate trees raise
    :class:`NoPathError` at once: no search can connect them (``projections``, the
    number of edges out of image frames, says whether an image may link the trees; the
    error then says so).
    """
    t = info.get(target)
    if t is None:
        t = tree_fill(g, info, target)
    s = info.get(source)
    if s is None:
        s = tree_fill(g, info, source)
    if t is False or s is False:
        return None  # a cycle of parents: leave it to the general search
    a, b = target, source
    (pa, da), (pb, db) = t, s
    up_target, up_source = [a], [b]
    while da > db:
        a = pa
        up_target.append(a)
        pa, da = info[a]
    while db > da:
        b = pb
        up_source.append(b)
        pb, db = info[b]
    while a != b:
        if pa is None:  # two roots: separate trees (every frame has <= 1 parent)
            raise no_path(g, target, source, 0, None if projections else ([a], [b]), projections)
        a, b = pa, pb
        up_target.append(a)
        up_source.append(b)
        pa, pb = info[a][0], info[b][0]
    up_source.pop()
    up_source.reverse()
    path = (*up_target, *up_source)
    if images:  # (the caller may know that none is on the way)
        kinds = g._node
        for n in path[1:-1]:
            if kinds[n]["kind"] == "image":
                return None
    return path

def tree_fill(g: nx.DiGraph, info: dict, node: str):
    """``(parent, depth)`` of ``node`` and of its uncached ancestors, into ``info``;
    False (for each of them) when the parents above ``node`` form a cycle. A frame's
    parent is its spatial one: an image frame above a camera (the projection's parent)
    is not on any path between spatial frames."""
    pred, nodes = g._pred, g._node
    chain = []
    on_chain = set()
    n = node
    while n not in info:
        if n in on_chain:  # parents form a cycle
            for m in chain:
                info[m] = False
            return False
        chain.append(n)
        on_chain.add(n)
        parent = None
        for p in pred[n]:
            if nodes[p]["kind"] != "image":
                parent = p
                break
        if parent is None:
            info[n] = (None, 0)
            chain.pop()
            break
        n = parent
    above = info[n]
    if above is False:
        for m in chain:
            info[m] = False
        return False
    depth = above[1]
    for m in reversed(chain):
        depth += 1
        info[m] = (n, depth)
        n = m
    return info[node]

def bfs_path(g: nx.DiGraph, target: str, source: str, multi_parent: int,
             projections: int = 0) -> tuple[str, ...]:
    """Fewest edges; among equals, the lexicographically smallest frame sequence.

    Edges are walked either way, but never out of an image frame (a projection cannot
    be walked backwards). ``multi_parent`` and ``projections`` go to :func:`no_path`
    when the search fails.
    """
    nodes, pred, succ = g._node, g._pred, g._succ  # adjacency dicts: no view objects

    def neighbours(n):
        return pred[n].keys() | succ[n].keys()

    dist = {source: 0}
    frontier = deque([source])
    found = False
    while frontier and not found:
        nxt = deque()
        for n in frontier:
            if n != source and nodes[n]["kind"] == "image":
                continue  # pixels are a dead end: no edge leaves an image backwards
            for m in neighbours(n):
                if m not in dist:
                    dist[m] = dist[n] + 1
                    if m == target:
                        found = True
                    nxt.append(m)
        frontier = nxt
    if not found:
        raise no_path(g, target, source, multi_parent, None, projections)
    path = [target]
    node = target
    while node != source:
        d = dist[node] - 1
        node = min(m for m in neighbours(node) if dist.get(m) == d and
                   (m == source or nodes[m]["kind"] != "image"))
        path.append(node)
    return tuple(path)

def no_path(g: nx.DiGraph, target: str, source: str, multi_parent: int,
            roots=None, projections: int = 0) -> NoPathError:
    """The error for frames without a path between them, naming the roots above each
    (the ancestors without parents: O(depth) in a tree, never the whole component).
    ``roots`` may give them when the caller knows them already. ``multi_parent`` (frames
    with several spatial parents) and ``projections`` (edges out of image frames) say
    whether frames below no common ancestor may still be linked, below them or through
    an image: only then is there a search, ending with the smaller component."""
    if roots is None:
        above_t, rt = _ancestors(g._pred, target)
        above_s, rs = _ancestors(g._pred, source)
        # A common ancestor connects them; the search failed, so only through an image
        # frame. With several parents they may also meet below: search for that.
        if not above_t.isdisjoint(above_s) or ((multi_parent or projections)
                                               and _connected(g, target, source)):
            return NoPathError(
                f"no path from {target!r} to {source!r}: they are connected only through "
                "an image frame, and a projection cannot be walked backwards",
                target=target, source=source)
    else:
        rt, rs = roots
    return NoPathError(
        f"no path from {target!r} to {source!r}: they are in separate trees (roots "
        f"{', '.join(map(repr, rt[:5])) or 'none'} vs "
        f"{', '.join(map(repr, rs[:5])) or 'none'})",
        target=target, source=source, target_roots=rt, source_roots=rs)

def _ancestors(pred: dict, node: str) -> tuple[set, list]:
    """``node`` and every frame above it, and those of them without parents (sorted)."""
    seen = {node}
    stack = [node]
    roots = []
    while stack:
        n = stack.pop()
        parents = pred[n]
        if not parents:
            roots.append(n)
        for p in parents:
            if p not in seen:
                seen.add(p)
                stack.append(p)
    return seen, sorted(roots)

def _connected(g: nx.DiGraph, a: str, b: str) -> bool:
    """Whether ``a`` and ``b`` are in one component, edges taken either way: a search
    from both ends in turns, so it ends once the smaller component is exhausted."""
    pred, succ = g._pred, g._succ
    seen = ({a}, {b})
    stacks = ([a], [b])
    side = 0
    while stacks[0] and stacks[1]:
        mine, other, stack = seen[side], seen[1 - side], stacks[side]
        n = stack.pop()
        for nbrs in (pred[n], succ[n]):
            for m in nbrs:
                if m in other:
                    return True
                if m not in mine:
                    mine.add(m)
                    stack.append(m)
        side = 1 - side
    return False
