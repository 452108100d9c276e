"""The ``framegraph`` command line: serve, store, demo, lookup, tree, check, load, dump.

Every command prints one clear line and exits non-zero on error; ``--help`` works on
each. Commands that talk to a running service take ``--url`` (default
``$FRAMEGRAPH_URL`` or ``http://127.0.0.1:8000``) and ``--token`` (default
``$FRAMEGRAPH_TOKEN``); ``load`` and ``dump`` can work on a store file directly with
``--store``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from .errors import FrameGraphError, InvalidInputError

__all__ = ["main"]

DEFAULT_URL = "http://127.0.0.1:8000"
CALIBRATION_FORMAT = "framegraph-calibration/1"


# ----------------------------------------------------------------------------- serve
# serve options that are settings, with their types (the command line overrides FRAMEGRAPH_*)
_SERVE_SETTINGS = ("host", "port", "store", "token", "token_file", "read_token",
                   "read_token_file", "max_body_bytes", "max_json_bytes", "header_timeout",
                   "body_timeout", "keep_alive_timeout", "max_connections")
_SECRET_OPTIONS = ("token", "read_token")


def _hide_tokens(args) -> None:
    """Re-run ``serve`` with ``--token``/``--read-token`` moved into the environment.

    A command line is readable by every user of the machine (``ps``, /proc/PID/cmdline);
    the environment of a process only by its user. ``exec`` replaces the command line
    (same process id) before the service starts. The files or the environment variables
    are still the better way: the token is visible for the few milliseconds until here.
    """
    given = {k: getattr(args, k) for k in _SECRET_OPTIONS if getattr(args, k) is not None}
    if not given or not getattr(args, "from_command_line", False):
        return
    env = dict(os.environ)
    env.update({f"FRAMEGRAPH_{k.upper()}": v for k, v in given.items()})
    argv = [sys.executable, "-m", "framegraph", "serve"]
    for key in _SERVE_SETTINGS:
        value = getattr(args, key)
        if value is not None and key not in _SECRET_OPTIONS:
            argv += [f"--{key.replace('_', '-')}", str(value)]
    if args.demo:
        argv.append("--demo")
    argv += ["--log-level", args.log_level]
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, argv, env)


def cmd_serve(args) -> int:
    _hide_tokens(args)
    from api import Settings, create_app
    from api.server import serve

    overrides = {}
    for key in _SERVE_SETTINGS:
        value = getattr(args, key)
        if value is not None:
            overrides[key] = value
    if args.demo:
        overrides["demo"] = True
    try:
        settings = Settings(**overrides)
    except ValueError as exc:  # pydantic's ValidationError: one line per problem, joined
        problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or 'settings'}: {e['msg']}"
                             for e in getattr(exc, "errors", lambda: [])()) or str(exc)
        raise InvalidInputError(f"invalid settings: {problems}") from None
    app = create_app(settings)
    where = "in memory (nothing kept)" if settings.store == ":memory:" else \
        os.path.abspath(settings.store)
    print(f"framegraph {app.version}: serving on http://{settings.host}:{settings.port} "
          f"(store: {where}; docs at /docs)", file=sys.stderr, flush=True)
    serve(app, settings, log_level=args.log_level)
    return 0


def cmd_demo(args) -> int:
    from .demo import worked_example

    print(worked_example())
    return 0


# ----------------------------------------------------------------------------- remote
def _client(args):
    from .client import Client

    return Client(args.url, token=args.token, timeout=args.timeout)


def _format_lookup(res) -> str:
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


def cmd_lookup(args) -> int:
    with _client(args) as c:
        count = 0
        while True:
            res = c.lookup(args.target, args.source, args.time)
            print(f"T_{res.target}_{res.source}  ({res.target} <- {res.source})")
            print(_format_lookup(res), flush=True)
            count += 1
            if not args.watch or (args.count and count >= args.count):
                return 0
            time.sleep(1.0 / args.rate)


def _tree_lines(frames: list[dict], edges: dict) -> list[str]:
    by_name = {f["name"]: f for f in frames}
    roots = [f["name"] for f in frames if not f["parents"]]
    lines: list[str] = []
    shown: set[str] = set()

    def walk(name: str, depth: int, via: str | None):
        f = by_name[name]
        tag = f" [{f['kind']}]" if f["kind"] != "spatial" else ""
        edge = f"  ({via})" if via else ""
        again = name in shown
        lines.append("  " * depth + name + tag + edge + ("  (see above)" if again else ""))
        if again:
            return
        shown.add(name)
        for child in f["children"]:
            e = edges.get((name, child), {})
            kind = e.get("kind", "?")
            desc = f"{kind}, static" if e.get("static") else f"{kind}, dynamic, " \
                f"{e.get('samples', 0)} samples" + (", STALE" if e.get("stale") else "")
            walk(child, depth + 1, desc)

    for r in sorted(roots):
        walk(r, 0, None)
    for f in frames:  # frames only on loops of parents
        if f["name"] not in shown:
            walk(f["name"], 0, None)
    return lines


def cmd_tree(args) -> int:
    with _client(args) as c:
        frames = c.frames_raw()
        edges = {(e["parent"], e["child"]): e for e in c.edges_raw()}
    if not frames:
        print("(no frames)")
        return 0
    print("\n".join(_tree_lines(frames, edges)))
    return 0


def cmd_check(args) -> int:
    with _client(args) as c:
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


# ----------------------------------------------------------------------------- load / dump
def _read_calibration(path: str) -> tuple[list[tuple], list[dict]]:
    """``(parent, child, Transform)`` items and frame entries of a calibration file.

    YAML or JSON, see ``docs/calibration-file.md``. Everything is checked before anything
    is applied; an error names the file and the entry.
    """
    from .wire import transform_from_wire

    text = Path(path).read_text()
    if path.endswith((".yaml", ".yml")):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise InvalidInputError(f"{path}: not valid YAML: {exc}", field="file") from None
    else:
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise InvalidInputError(f"{path}: not valid JSON: {exc}", field="file") from None
    if not isinstance(data, dict) or not isinstance(data.get("transforms"), list):
        raise InvalidInputError(f"{path}: a calibration file is a mapping with a list "
                                "'transforms' (see docs/calibration-file.md)", field="file")
    items = []
    for i, t in enumerate(data["transforms"]):
        if not isinstance(t, dict) or "parent" not in t or "child" not in t:
            raise InvalidInputError(f"{path}: transforms[{i}] needs 'parent' and 'child'",
                                    field=f"transforms[{i}]")
        if "stamp" in t or "ttl" in t:
            raise InvalidInputError(f"{path}: transforms[{i}] has a stamp or ttl; a calibration "
                                    "file holds static transforms only", field=f"transforms[{i}]")
        body = {k: v for k, v in t.items() if k not in ("parent", "child")}
        try:
            items.append((t["parent"], t["child"], transform_from_wire(body)))
        except FrameGraphError as exc:
            raise type(exc)(f"{path}: transforms[{i}] ({t['parent']} -> {t['child']}): "
                            f"{exc.message}", **exc.details) from None
    frames = data.get("frames") or []
    if not isinstance(frames, list):
        raise InvalidInputError(f"{path}: 'frames' must be a list", field="frames")
    for i, f in enumerate(frames):
        if not isinstance(f, dict) or not isinstance(f.get("name"), str):
            raise InvalidInputError(f"{path}: frames[{i}] needs a 'name'", field=f"frames[{i}]")
        extra = set(f) - {"name", "kind", "description"}
        if extra:
            raise InvalidInputError(f"{path}: frames[{i}] has unknown keys {sorted(extra)}; a "
                                    "frame has name, kind, description", field=f"frames[{i}]")
    implied = {}  # the kind each transform gives its frames, checked before anything is sent
    for parent, child, T in items:
        implied[parent] = "image" if T.is_projection else "spatial"
        implied.setdefault(child, "spatial")
    for i, f in enumerate(frames):
        kind = f.get("kind", "spatial")
        if f["name"] in implied and implied[f["name"]] != kind:
            raise InvalidInputError(
                f"{path}: frames[{i}] declares {f['name']!r} {kind}, but its transforms make "
                f"it {implied[f['name']]}", field=f"frames[{i}].kind")
    return items, frames


def _write_calibration(edges, frames, fmt: str) -> str:
    data = {"format": CALIBRATION_FORMAT,
            "frames": [{"name": f["name"], "kind": f["kind"],
                        **({"description": f["description"]} if f.get("description") else {})}
                       for f in frames],
            "transforms": [{"parent": e["parent"], "child": e["child"], "matrix": e["matrix"],
                            "kind": e["kind"]} for e in edges if e["static"]]}
    if fmt == "yaml":
        import yaml

        return yaml.safe_dump(data, sort_keys=False)
    return json.dumps(data, indent=2) + "\n"


def _local_graph(store_path: str):
    from .graph import FrameGraph
    from .store import SQLiteStore

    store = SQLiteStore(store_path)
    graph = FrameGraph()
    graph.apply_changes(store.load())
    graph.journal = store
    return graph, store


def cmd_load(args) -> int:
    items, frames = _read_calibration(args.file)
    if args.store:
        graph, store = _local_graph(args.store)
        try:
            graph.set_transforms(items)
            for f in frames:
                graph.add_frame(f["name"], f.get("kind", "spatial"), f.get("description"))
        finally:
            store.close()
    else:
        with _client(args) as c:
            c.set_transforms(items)  # one atomic batch first: a refused file changes nothing
            for f in frames:
                c.add_frame(f["name"], f.get("kind", "spatial"), f.get("description"))
    print(f"loaded {len(items)} transforms and {len(frames)} frames from {args.file}")
    return 0


def cmd_dump(args) -> int:
    from .wire import edge_to_wire, frame_to_wire

    if args.store:
        graph, store = _local_graph(args.store)
        store.close()
        frames = [frame_to_wire(f) for f in graph.frames()]
        edges = [edge_to_wire(e) for e in graph.edges()]
    else:
        with _client(args) as c:
            frames, edges = c.frames_raw(), c.edges_raw()
    text = _write_calibration(edges, frames, args.format)
    if args.output:
        Path(args.output).write_text(text)
    else:
        sys.stdout.write(text)
    return 0


# ----------------------------------------------------------------------------- parser
def _remote(p: argparse.ArgumentParser) -> None:
    p.add_argument("--url", default=os.environ.get("FRAMEGRAPH_URL", DEFAULT_URL),
                   help="service URL (default $FRAMEGRAPH_URL or %(default)s)")
    p.add_argument("--token", default=os.environ.get("FRAMEGRAPH_TOKEN"),
                   help="bearer token (default $FRAMEGRAPH_TOKEN)")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds (default %(default)s)")


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0; got {text}")
    return value


def _store_cli():
    from .store import commands

    return commands


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="framegraph", description="framegraph: a frame-graph "
                                     "(transform tree) service and its tools.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("serve", help="run the REST service (the main job)",
                       description="Run the REST service on the embedded SQLite store. "
                       "Settings not given here come from FRAMEGRAPH_* variables.")
    p.add_argument("--host", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="TCP port (default 8000)")
    p.add_argument("--store", help="SQLite store file, or :memory: (default framegraph.db)")
    p.add_argument("--token", help="bearer token required for writes (visible to other users "
                   "until the service starts: prefer --token-file or $FRAMEGRAPH_TOKEN)")
    p.add_argument("--token-file", help="file whose first line is the write token")
    p.add_argument("--read-token", help="bearer token required for reads too (prefer "
                   "--read-token-file or $FRAMEGRAPH_READ_TOKEN)")
    p.add_argument("--read-token-file", help="file whose first line is the read token")
    p.add_argument("--max-body-bytes", type=int, help="largest body, .npy included "
                   "(default 268435456)")
    p.add_argument("--max-json-bytes", type=int,
                   help="largest body of any other type, JSON included (default 16777216)")
    p.add_argument("--header-timeout", type=_positive,
                   help="seconds to send a request's headers (default 10)")
    p.add_argument("--body-timeout", type=_positive,
                   help="seconds to send a request's body (default 60)")
    p.add_argument("--keep-alive-timeout", type=_positive,
                   help="seconds an idle kept-alive connection stays open (default 5)")
    p.add_argument("--max-connections", type=int, help="most open connections (default 10000)")
    p.add_argument("--demo", action="store_true",
                   help="load the course notes' example frames into an empty store")
    p.add_argument("--log-level", default="info",
                   choices=["critical", "error", "warning", "info", "debug"])
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("store", help="check or recover a store file (never deletes anything)")
    store_sub = p.add_subparsers(dest="store_command", required=True, metavar="ACTION")
    q = store_sub.add_parser("check", help="say whether the service would open FILE, and why not")
    q.add_argument("file")
    q.set_defaults(func=lambda a: _store_cli().cmd_store_check(a))
    q = store_sub.add_parser("recover", help="copy what FILE still holds into a new file")
    q.add_argument("file")
    q.add_argument("-o", "--output", help="the new file (default FILE.recovered-<time>.db)")
    q.set_defaults(func=lambda a: _store_cli().cmd_store_recover(a))

    p = sub.add_parser("demo", help="print the course notes' worked example (no server)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("lookup", help="print T_target_source, like tf2_echo")
    p.add_argument("target")
    p.add_argument("source")
    p.add_argument("--time", type=float, help="seconds (default: latest common time)")
    p.add_argument("--watch", action="store_true", help="repeat at --rate Hz")
    p.add_argument("--rate", type=_positive, default=1.0, help="Hz for --watch (default 1)")
    p.add_argument("--count", type=int, default=0, help="stop --watch after N lookups")
    _remote(p)
    p.set_defaults(func=cmd_lookup)

    p = sub.add_parser("tree", help="print the frames as an indented tree")
    _remote(p)
    p.set_defaults(func=cmd_tree)

    p = sub.add_parser("check", help="print the loop consistency report")
    p.add_argument("--max-translation", type=float, default=1e-3,
                   help="tolerated translation residual (default %(default)s)")
    p.add_argument("--max-rotation", type=float, default=0.1,
                   help="tolerated rotation residual in degrees (default %(default)s)")
    _remote(p)
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("load", help="load static frames from a calibration file (YAML/JSON)")
    p.add_argument("file")
    p.add_argument("--store", help="write to this store file instead of a running service")
    _remote(p)
    p.set_defaults(func=cmd_load)

    p = sub.add_parser("dump", help="write the static frames as a calibration file")
    p.add_argument("--format", choices=["yaml", "json"], default="yaml")
    p.add_argument("-o", "--output", help="file to write (default: standard output)")
    p.add_argument("--store", help="read this store file instead of a running service")
    _remote(p)
    p.set_defaults(func=cmd_dump)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.from_command_line = argv is None
    try:
        return int(args.func(args) or 0)
    except FrameGraphError as exc:
        print(f"framegraph {args.command}: error: {exc.message}", file=sys.stderr)
        return 1
    except (OSError, ValueError) as exc:
        print(f"framegraph {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())



