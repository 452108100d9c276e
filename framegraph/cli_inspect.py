"""The commands that read a graph and print what they find: ``lookup`` (tf2_echo),
``echo-changes``, ``tree``, ``check`` and ``view-frames`` (ROS's view_frames).

Each reads a running service through the client that :mod:`framegraph.cli` passes in
(``client_factory(args)``, from ``--url``, ``--token`` and ``--timeout``); ``view-frames``
can read a store file instead (``local_graph(path)``, for ``--store``). None writes.

* ``lookup`` prints ``T_target_source`` (:func:`format_lookup`); with ``--watch`` it
  follows the pair over the stream, printing on change at most ``--rate`` times a second.
* ``echo-changes`` prints the change feed, one JSON line per record.
* ``tree`` prints the frames as an indented tree (:func:`tree_lines`), each edge with its
  kind and history.
* ``check`` prints the loop consistency report; its exit status is 1 when a loop exceeds
  the tolerances or cannot be composed.
* ``view-frames`` draws the tree with Graphviz, or writes its ``.dot`` source.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from .cli_tools import exit_when_stdout_closes
from .errors import FrameGraphError, InvalidInputError, ServiceUnavailableError

__all__ = ["format_lookup", "tree_lines", "cmd_lookup", "cmd_echo_changes", "cmd_tree",
           "cmd_check", "cmd_view_frames"]


def format_lookup(res) -> str:
    """A lookup answer as ``framegraph lookup`` prints it: time, path, kind, the
    translation and rotation of a rigid answer, and the matrix."""
    T = res.transform
    lines = [f"- At time {res.time if res.time is not None else 'static'}, "
             f"path: {' -> '.join(res.path)}", f"- Kind: {T.kind.value}"]
    if T.kind.value == "rigid":
        import warnings

        q = T.as_quaternion()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rpy = T.as_rpy(degrees=True)
        t = T.translation
        lines += [f"- Translation: [{t[0]:.6f}, {t[1]:.6f}, {t[2]:.6f}]",
                  f"- Rotation: in Quaternion [x, y, z, w] [{q[0]:.6f}, {q[1]:.6f}, "
                  f"{q[2]:.6f}, {q[3]:.6f}]",
                  f"            in RPY (degree) [{rpy[0]:.3f}, {rpy[1]:.3f}, {rpy[2]:.3f}]"]
    lines.append("- Matrix:")
    lines += ["  " + " ".join(f"{v:10.6f}" for v in row) for row in T.matrix]
    return "\n".join(lines)


def cmd_lookup(args, client_factory) -> int:
    if args.watch and args.time is None:
        return _watch_lookup(args, client_factory)
    with client_factory(args) as c:
        count = 0
        while True:
            res = c.lookup(args.target, args.source, args.time)
            print(f"T_{res.target}_{res.source}  ({res.target} <- {res.source})")
            print(format_lookup(res), flush=True)
            count += 1
            if not args.watch or (args.count and count >= args.count):
                return 0
            time.sleep(1.0 / args.rate)


def _watch_lookup(args, client_factory) -> int:
    """``lookup --watch``: follow the pair over the stream (pushed on change, at most
    ``--rate`` Hz), not by polling."""
    exit_when_stdout_closes()
    with client_factory(args) as c, c.stream() as s:
        count = 0
        it = s.lookups(args.target, args.source, max_rate_hz=args.rate)
        while True:
            try:
                res = next(it)
            except ServiceUnavailableError as exc:  # the stream is gone for good
                print(f"error: {exc.message}", file=sys.stderr, flush=True)
                return 1
            except FrameGraphError as exc:  # not resolvable yet: say so and keep following
                print(f"waiting: {exc.message}", file=sys.stderr, flush=True)
                continue
            print(f"T_{res.target}_{res.source}  ({res.target} <- {res.source})")
            print(format_lookup(res), flush=True)
            count += 1
            if args.count and count >= args.count:
                return 0


def cmd_echo_changes(args, client_factory) -> int:
    """Print the change feed, one JSON line per record (``seq``, ``version``, ``change``)."""
    from .wire import change_to_wire

    exit_when_stdout_closes()
    with client_factory(args) as c, c.stream() as s:
        for count, ev in enumerate(s.changes(since=args.since), 1):
            line = {"seq": ev.seq, "version": ev.version}
            if ev.resync_required:
                line["resync_required"] = True
            else:
                line["change"] = change_to_wire(ev.change)
            print(json.dumps(line), flush=True)
            if args.count and count >= args.count:
                return 0
    return 0


_MAX_INDENT = 64  # deeper lines keep this indentation and say their depth


def _edge_desc(e: dict) -> str:
    kind = e.get("kind", "?")
    if e.get("static"):
        desc = f"{kind}, static"
    else:
        desc = f"{kind}, dynamic, {e.get('samples', 0)} samples" + \
            (", STALE" if e.get("stale") else "")
    return desc + (", redundant" if e.get("role") == "redundant" else "")


def tree_lines(frames: list[dict], edges: dict) -> list[str]:
    """The indented tree, walked with an explicit stack (any depth, no recursion)."""
    by_name = {f["name"]: f for f in frames}
    roots = [f["name"] for f in frames if not f["parents"]]
    lines: list[str] = []
    shown: set[str] = set()

    def walk(root: str) -> None:
        stack: list[tuple[str, int, str | None]] = [(root, 0, None)]
        while stack:
            name, depth, via = stack.pop()
            f = by_name[name]
            tag = f" [{f['kind']}]" if f["kind"] != "spatial" else ""
            edge = f"  ({via})" if via else ""
            again = name in shown
            indent = "  " * min(depth, _MAX_INDENT)
            if depth > _MAX_INDENT:
                indent += f"[depth {depth}] "
            lines.append(indent + name + tag + edge + ("  (see above)" if again else ""))
            if again:
                continue
            shown.add(name)
            for child in reversed(f["children"]):  # popped in the listed order
                stack.append((child, depth + 1, _edge_desc(edges.get((name, child), {}))))

    for r in sorted(roots):
        walk(r)
    for f in frames:  # frames only on loops of parents
        if f["name"] not in shown:
            walk(f["name"])
    return lines


def cmd_tree(args, client_factory) -> int:
    with client_factory(args) as c:
        frames = c.frames_raw()
        edges = {(e["parent"], e["child"]): e for e in c.edges_raw()}
    if not frames:
        print("(no frames)")
        return 0
    print("\n".join(tree_lines(frames, edges)))
    return 0


def cmd_check(args, client_factory) -> int:
    with client_factory(args) as c:
        loops = c.check_consistency()
    if not loops:
        print("no loops: nothing to check (the graph is a forest)")
        return 0
    worst = 0
    for r in loops:
        name = " -> ".join(r.frames + (r.frames[0],))
        if r.error:
            print(f"loop {name}: could not be composed: {r.error}")
            worst = 1
            continue
        ok = r.translation_error <= args.max_translation and \
            r.rotation_error_deg <= args.max_rotation
        print(f"loop {name}: translation error {r.translation_error:.6g}, rotation error "
              f"{r.rotation_error_deg:.6g} deg  {'ok' if ok else 'EXCEEDS TOLERANCE'}")
        worst = max(worst, 0 if ok else 1)
    return worst


def cmd_view_frames(args, client_factory, local_graph) -> int:
    from .view_frames import FORMATS, frames_dot, render_dot

    fmt = args.format or Path(args.output).suffix.lstrip(".").lower()
    if fmt not in (*FORMATS, "dot"):
        raise InvalidInputError(f"cannot tell the picture format of {args.output!r}; name the "
                                f"file .{', .'.join(FORMATS)} or .dot, or give --format")
    if args.store:
        graph, store = local_graph(args.store)
        store.close()
        dot = frames_dot(graph)
    else:
        with client_factory(args) as c:
            dot = frames_dot(c)
    data = dot.encode() if fmt == "dot" else render_dot(dot, fmt)
    Path(args.output).write_bytes(data)
    print(f"wrote {args.output} ({fmt}, {len(data)} bytes)")
    return 0
