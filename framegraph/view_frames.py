"""A ``view_frames`` picture of a frame graph: DOT text for Graphviz, rendered by ``dot``.

ROS's ``view_frames`` draws the tf tree top-down with each edge's broadcaster, rate and
buffer; this module does the same for a :class:`~framegraph.graph.FrameGraph` (or a
:class:`~framegraph.client.Client`, which has the same ``frames``, ``edges`` and
``check_consistency`` methods). :func:`frames_dot` writes the DOT text (no Graphviz
needed); :func:`render_dot` lays it out with Graphviz's ``dot`` program (Debian package
``graphviz``), run as a subprocess with bounded input and a timeout;
:func:`view_frames` does both.

Each edge is labelled with its kind, and for a dynamic edge its update rate (from the
stamps of its buffer), newest stamp, age and buffer length; a static edge says
``static``. Redundant edges (a second measurement of a relation the tree holds) are
dashed, out of the layout's ranking, and labelled with the residual of their loop.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import threading
from collections.abc import Iterable
from dataclasses import dataclass

from .errors import InvalidInputError, LimitExceededError, ServiceUnavailableError

__all__ = ["EdgeView", "edge_views", "frames_dot", "render_dot", "view_frames", "FORMATS",
           "MAX_DOT_BYTES", "DOT_TIMEOUT"]

#: Output formats :func:`render_dot` accepts, and their media types.
FORMATS = {"svg": "image/svg+xml", "pdf": "application/pdf", "png": "image/png"}
#: The largest DOT text handed to ``dot`` (a graph far past any lab's size).
MAX_DOT_BYTES = 4 * 1024 * 1024
#: Seconds ``dot`` may take before it is killed.
DOT_TIMEOUT = 20.0
GRAPHVIZ_PACKAGE = "graphviz"
#: At most this many ``dot`` processes run at once (a busy service queues the rest).
MAX_CONCURRENT_RENDERS = 2
_renders = threading.BoundedSemaphore(MAX_CONCURRENT_RENDERS)


@dataclass(frozen=True)
class EdgeView:
    """What the picture says about one edge ``parent -> child``.

    ``role`` is ``"tree"`` or ``"redundant"``; ``residual`` is
    ``(translation_error, rotation_error_deg)`` of the worst loop through a redundant
    edge (None when unknown or for tree edges); ``rate`` is in Hz (None when static or
    with fewer than two samples).
    """

    parent: str
    child: str
    kind: str
    role: str
    static: bool
    rate: float | None
    last_stamp: float | None
    age: float | None
    samples: int
    stale: bool
    residual: tuple[float, float] | None

    def label_lines(self) -> list[str]:
        """The lines of the edge's label, top to bottom.

        The first line is the edge's label in ``GET /graph.dot`` (kind, dynamic with its
        sample count, redundant), so the two name an edge alike.
        """
        first = self.kind if self.static else f"{self.kind}, dynamic ({self.samples} samples)"
        lines = [first if self.role == "tree" else f"{first}, redundant"]
        if self.static:
            lines.append("static")
        else:
            lines.append("rate " + (f"{self.rate:.4g} Hz" if self.rate is not None else "n/a"))
            lines.append("newest " + (f"{self.last_stamp:.3f}" if self.last_stamp is not None
                                      else "n/a"))
            age = "n/a" if self.age is None or not math.isfinite(self.age) else f"{self.age:.3g} s"
            lines.append(f"age {age}" + (" (stale)" if self.stale else ""))
            lines.append(f"buffer {self.samples}")
        if self.role == "redundant":
            if self.residual is None:
                lines.append("residual n/a")
            else:
                t, r = self.residual
                lines.append(f"residual {t:.3g} / {r:.3g} deg")
        return lines


def _role(edge, frame_kinds: dict[str, str], spatial_parents: dict[str, list[str]]) -> str:
    role = getattr(edge, "role", None)
    if role is not None:
        return str(role)
    # graphs from before edges had roles: a frame's first spatial parent (by name) is its
    # tree parent and any further spatial parent a redundant measurement
    if frame_kinds.get(edge.parent) == "image":
        return "tree"
    parents = spatial_parents.get(edge.child, [])
    return "tree" if not parents or parents[0] == edge.parent else "redundant"


def _loop_edges(report) -> list[tuple[str, str]]:
    """The frame pairs a loop report covers: its ``edge`` if it names one, else every
    consecutive pair of its frames (either direction)."""
    edge = getattr(report, "edge", None)
    if edge is not None:
        if isinstance(edge, dict):
            return [(edge["parent"], edge["child"])]
        return [tuple(edge)[:2]]
    frames = tuple(report.frames)
    return [(a, b) for a, b in zip(frames, frames[1:] + frames[:1], strict=True)]


def edge_views(graph, loops: Iterable | None = None) -> list[EdgeView]:
    """One :class:`EdgeView` per edge of ``graph``, in ``graph.edges()`` order.

    ``loops`` defaults to ``graph.check_consistency()``; a redundant edge gets the worst
    residual (by translation) of the composable loops through it.

    Examples
    --------
    >>> import framegraph as fg
    >>> g = fg.FrameGraph()
    >>> g.set_transform("world", "robot", fg.Transform.from_translation([1, 0, 0]), stamp=1.0)
    True
    >>> g.set_transform("world", "robot", fg.Transform.from_translation([2, 0, 0]), stamp=1.5)
    False
    >>> v = edge_views(g)[0]
    >>> v.role, v.static, v.rate, v.samples, v.last_stamp
    ('tree', False, 2.0, 2, 1.5)
    """
    frames = graph.frames()
    kinds = {f.name: str(f.kind) for f in frames}
    spatial_parents = {f.name: sorted(p for p in f.parents if kinds.get(p) != "image")
                       for f in frames}
    if loops is None:
        loops = graph.check_consistency()
    worst: dict[frozenset, tuple[float, float]] = {}
    for report in loops:
        if report.translation_error is None or report.rotation_error_deg is None:
            continue
        res = (float(report.translation_error), float(report.rotation_error_deg))
        for a, b in _loop_edges(report):
            key = frozenset((a, b))
            if key not in worst or res > worst[key]:
                worst[key] = res
    out = []
    for e in graph.edges():
        role = _role(e, kinds, spatial_parents)
        rate = None
        if not e.static and e.samples > 1 and e.first_stamp is not None \
                and e.last_stamp is not None and e.last_stamp > e.first_stamp:
            rate = (e.samples - 1) / (e.last_stamp - e.first_stamp)
        out.append(EdgeView(
            parent=e.parent, child=e.child, role=role,
            # a dynamic edge whose history was cleared has no value until its next sample
            kind="cleared" if e.transform is None else e.transform.kind.value,
            static=e.static, rate=rate, last_stamp=e.last_stamp, age=e.age,
            samples=e.samples, stale=bool(e.stale),
            residual=worst.get(frozenset((e.parent, e.child))) if role == "redundant" else None))
    return out


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _label(lines: list[str]) -> str:
    # \l ends a left-justified line in a Graphviz label
    return '"' + "".join(
        line.replace("\\", "\\\\").replace('"', '\\"') + "\\l" for line in lines) + '"'


def frames_dot(graph, loops: Iterable | None = None) -> str:
    """The graph as Graphviz DOT text, ranked top-down from the roots of its trees.

    Spatial frames are ellipses, image frames boxes; redundant edges are dashed, do not
    constrain the ranking, and are coloured red.

    Examples
    --------
    >>> import framegraph as fg
    >>> g = fg.FrameGraph()
    >>> g.set_transform("world", "robot", fg.Transform.from_translation([1, 0, 0]))
    True
    >>> print(frames_dot(g))  # doctest: +ELLIPSIS
    digraph frames {
      rankdir=TB;
    ...
      "robot" [shape=ellipse];
      "world" [shape=ellipse];
      "world" -> "robot" [label="rigid\\lstatic\\l"];
    }
    """
    views = edge_views(graph, loops)
    lines = ["digraph frames {", "  rankdir=TB;",
             '  node [fontname="Helvetica", fontsize=11];',
             '  edge [fontname="Helvetica", fontsize=9];']
    for f in graph.frames():
        shape = "box" if str(f.kind) == "image" else "ellipse"
        lines.append(f"  {_quote(f.name)} [shape={shape}];")
    for v in views:
        attrs = [f"label={_label(v.label_lines())}"]
        if v.role == "redundant":
            attrs += ["style=dashed", "color=red", "fontcolor=red", "constraint=false"]
        elif v.stale:
            attrs += ["color=orange"]
        lines.append(f"  {_quote(v.parent)} -> {_quote(v.child)} [{', '.join(attrs)}];")
    lines.append("}")
    return "\n".join(lines)


def render_dot(dot_text: str, fmt: str = "svg", *, program: str = "dot",
               timeout: float = DOT_TIMEOUT, max_bytes: int = MAX_DOT_BYTES) -> bytes:
    """Lay out ``dot_text`` with Graphviz and return the picture's bytes.

    Raises
    ------
    ServiceUnavailableError
        ``program`` is not installed (it names the Debian package ``graphviz``).
    LimitExceededError
        The text is over ``max_bytes``, or ``dot`` did not finish within ``timeout`` s.
    InvalidInputError
        An unknown ``fmt``, or ``dot`` refused the text (its message is quoted).

    Examples
    --------
    >>> svg = render_dot('digraph { a -> b }')  # doctest: +SKIP
    >>> svg.startswith(b'<?xml')                # doctest: +SKIP
    True
    """
    if fmt not in FORMATS:
        raise InvalidInputError(f"unknown picture format {fmt!r}; expected one of "
                                f"{', '.join(FORMATS)}", field="format", value=fmt)
    data = dot_text.encode()
    if len(data) > max_bytes:
        raise LimitExceededError(f"the graph's DOT text is {len(data)} bytes, over the "
                                 f"{max_bytes} bytes this renderer lays out", limit=max_bytes)
    exe = shutil.which(program)
    if exe is None:
        raise ServiceUnavailableError(
            f"Graphviz's {program!r} program is not installed, so the graph cannot be drawn; "
            f"install the package {GRAPHVIZ_PACKAGE!r} (Debian: apt-get install "
            f"{GRAPHVIZ_PACKAGE}), or use the DOT text (GET /graph.dot)",
            missing=GRAPHVIZ_PACKAGE, program=program)
    if not _renders.acquire(timeout=timeout):
        raise ServiceUnavailableError(f"{MAX_CONCURRENT_RENDERS} pictures are being drawn "
                                      f"already and none finished within {timeout:g} s; "
                                      "try again later")
    try:
        done = subprocess.run([exe, f"-T{fmt}"], input=data, capture_output=True,
                              timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        raise LimitExceededError(f"Graphviz did not lay out the graph within {timeout:g} s; "
                                 "the graph is too large to draw", limit=timeout) from None
    finally:
        _renders.release()
    if done.returncode != 0:
        message = done.stderr.decode(errors="replace").strip()[:500]
        raise InvalidInputError(f"Graphviz refused the DOT text: {message}",
                                field="dot", returncode=done.returncode)
    return done.stdout


def view_frames(graph, fmt: str = "svg", **kw) -> bytes:
    """:func:`frames_dot` of ``graph`` rendered by :func:`render_dot` as ``fmt``.

    Examples
    --------
    >>> import framegraph as fg
    >>> g = fg.FrameGraph()
    >>> g.set_transform("world", "robot", fg.Transform.from_translation([1, 0, 0]))
    True
    >>> b"robot" in view_frames(g)  # doctest: +SKIP
    True
    """
    return render_dot(frames_dot(graph), fmt, **kw)
