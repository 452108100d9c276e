"""The ``framegraph`` command line: serve, store, demo, lookup, tree, monitor, static, check,
view-frames, load, dump.

``load`` takes a calibration file (YAML/JSON) or a robot's URDF (``.urdf``, or XML whose
top element is ``<robot>``).

Every command prints one clear line and exits non-zero on error; ``--help`` works on
each. Commands that talk to a running service take ``--url`` (default
``$FRAMEGRAPH_URL`` or ``http://127.0.0.1:8000``) and ``--token`` (default
``$FRAMEGRAPH_TOKEN``); ``load`` and ``dump`` can work on a store file directly with
``--store``.

This module builds the parser and runs the command; the commands live by idea:
:mod:`framegraph.cli_serve` (``serve``), :mod:`framegraph.cli_inspect` (``lookup``,
``echo-changes``, ``tree``, ``check``, ``view-frames``), :mod:`framegraph.cli_tools`
(``monitor``, ``static``), :mod:`framegraph.cli_load` (``load``, ``dump`` of calibration
files) and :mod:`framegraph.store.commands` (``store``). They reach a graph through the
two factories here: a client of a running service, or a local graph over a store.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .cli_inspect import cmd_check, cmd_echo_changes, cmd_lookup, cmd_tree, cmd_view_frames
from .cli_inspect import format_lookup as _format_lookup  # noqa: F401 (re-exported, old name)
from .cli_serve import cmd_serve
from .cli_tools import add_monitor_parser, add_static_parser, cmd_monitor, cmd_static
from .errors import FrameGraphError, InvalidInputError

__all__ = ["main"]

DEFAULT_URL = "http://127.0.0.1:8000"
CALIBRATION_FORMAT = "framegraph-calibration/1"


# ----------------------------------------------------------------------------- demo
def cmd_demo(args) -> int:
    from .demo import worked_example

    print(worked_example())
    return 0


# ----------------------------------------------------------------------------- a graph to work on
def _client(args):
    """The client of the running service that ``--url``, ``--token``, ``--timeout`` name."""
    from .client import Client

    return Client(args.url, token=args.token, timeout=args.timeout)


def _local_graph(store_path: str):
    """A graph over the store ``--store`` names (a file, or redis://), and the store."""
    from .graph import FrameGraph
    from .robots import restore
    from .store import SQLiteStore
    from .store.redis_store import RedisStore, is_redis_url

    graph = FrameGraph()
    if is_redis_url(store_path):
        store = RedisStore(store_path)
        store.attach(graph)  # as one more replica: conditional writes on the shared store
        return graph, store
    store = SQLiteStore(store_path)
    changes = store.load()
    graph.apply_changes(changes)
    restore(graph, changes)
    graph.journal = store
    return graph, store


# ----------------------------------------------------------------------------- load / dump
def _is_urdf(path: str) -> bool:
    """A ``.urdf`` file, or XML whose top element is ``<robot``: a robot, not a calibration."""
    if path.lower().endswith(".urdf"):
        return True
    try:
        with open(path, "rb") as f:
            head = f.read(4096).lstrip(b"\xef\xbb\xbf \t\r\n")
    except OSError:
        return False
    return head.startswith(b"<") and b"<robot" in head


def _load_robot(args) -> int:
    opts = {"name": args.name, "prefix": args.prefix or "", "parent": args.parent}
    if args.store:
        from .robots import add_robot

        graph, store = _local_graph(args.store)
        try:
            info = add_robot(graph, Path(args.file), **opts)
        finally:
            store.close()
    else:
        with _client(args) as c:
            info = c.add_robot(Path(args.file), **opts)
    moving = sum(j.position is not None for j in info.joints)
    print(f"loaded robot {info.name!r} from {args.file}: {len(info.links)} links, "
          f"{len(info.joints)} joints ({moving} with a position), root frame {info.root!r}")
    return 0


def cmd_load(args) -> int:
    if _is_urdf(args.file):
        return _load_robot(args)
    if args.name or args.prefix or args.parent:
        raise InvalidInputError(f"{args.file}: --name, --prefix and --parent are for URDF "
                                "robots (a .urdf file)", field="file")
    from .cli_load import cmd_load as run

    return run(args, _client, _local_graph)


def cmd_dump(args) -> int:
    from .cli_load import cmd_dump as run

    return run(args, _client, _local_graph)


def _read_calibration(path: str, progress=None) -> tuple[list[dict], list[dict]]:
    from .cli_load import read_calibration

    return read_calibration(path, progress)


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


def _version() -> str:
    from . import __version__

    return __version__


def _store_cli():
    from .store import commands

    return commands


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="framegraph", description="framegraph: a frame-graph "
                                     "(transform tree) service and its tools.")
    parser.add_argument("--version", action="version", version=f"framegraph {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("serve", help="run the REST service (the main job)",
                       description="Run the REST service (and the /ws, /rosbridge and "
                       "/events streams) on a store: the embedded SQLite file by default, or "
                       "a Redis store shared by replicas. Settings not given here come from "
                       "FRAMEGRAPH_* variables.")
    p.add_argument("--host", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="TCP port (default 8000)")
    p.add_argument("--store", help="SQLite store file, :memory:, or redis://host:port/db "
                   "(a Redis store shared by replicas; default framegraph.db)")
    p.add_argument("--workers", type=int, help="worker processes sharing the port (more "
                   "than 1 needs a redis:// store)")
    p.add_argument("--token", help="bearer token required for writes (visible to other users "
                   "until the service starts: prefer --token-file or $FRAMEGRAPH_TOKEN)")
    p.add_argument("--rosbridge-port", type=int, dest="rosbridge_port",
                   help="also serve the rosbridge protocol at / on this port (e.g. 9090)")
    p.add_argument("--demo", nargs="?", const="notes", choices=["notes", "lab"],
                   help="load demo frames into an empty store: 'notes' (the course notes' "
                   "example; the default of a bare --demo) or 'lab' (an arm with a hand "
                   "camera, a table, a table camera, a redundant calibration, joint motion)")
    p.add_argument("--no-motion", action="store_true",
                   help="with --demo lab: do not play joint motion back")
    p.add_argument("--log-level", choices=["critical", "error", "warning", "info", "debug"],
                   help="log level (default $FRAMEGRAPH_LOG_LEVEL or info: one line per "
                   "request)")
    p.add_argument("--log-format", choices=["text", "json"],
                   help="log lines as text or one JSON object per line (default "
                   "$FRAMEGRAPH_LOG_FORMAT or text)")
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
    p.add_argument("--max-connections", type=int,
                   help="most open connections (default 32768, lowered to the file-descriptor "
                        "limit less 256)")
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("store", help="check or recover a store file (never deletes anything)")
    store_sub = p.add_subparsers(dest="store_command", required=True, metavar="ACTION")
    q = store_sub.add_parser("check", help="say whether the service would open FILE (or a "
                             "redis:// store), and why not")
    q.add_argument("file", metavar="FILE|URL")
    q.set_defaults(func=lambda a: _store_cli().cmd_store_check(a))
    q = store_sub.add_parser("recover", help="copy what FILE still holds into a new file")
    q.add_argument("file")
    q.add_argument("-o", "--output", help="the new file (default FILE.recovered-<time>.db)")
    q.set_defaults(func=lambda a: _store_cli().cmd_store_recover(a))

    p = sub.add_parser("demo", help="print the course notes' worked example (no server)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("lookup", help="print T_target_source, like tf2_echo")
    p.add_argument("target", help="the frame the answer maps into (T_target_source)")
    p.add_argument("source", help="the frame the answer maps from")
    p.add_argument("--time", type=float, help="seconds (default: latest common time)")
    p.add_argument("--watch", action="store_true",
                   help="follow the lookup over the stream: print on change, at most --rate Hz")
    p.add_argument("--rate", type=_positive, default=1.0,
                   help="most prints per second for --watch (default 1)")
    p.add_argument("--count", type=int, default=0, help="stop --watch after N lookups")
    _remote(p)
    p.set_defaults(func=lambda a: cmd_lookup(a, _client))

    p = sub.add_parser("echo-changes", help="print the change feed (one JSON line a record)")
    p.add_argument("--since", type=int, help="resume after this sequence number")
    p.add_argument("--count", type=int, default=0, help="stop after N records")
    _remote(p)
    p.set_defaults(func=lambda a: cmd_echo_changes(a, _client))

    p = sub.add_parser("tree", help="print the frames as an indented tree")
    _remote(p)
    p.set_defaults(func=lambda a: cmd_tree(a, _client))

    p = add_monitor_parser(sub, _remote, _positive)
    p.set_defaults(func=lambda a: cmd_monitor(a, _client))

    p = add_static_parser(sub, _remote)
    p.set_defaults(func=lambda a: cmd_static(a, _client, _local_graph))

    p = sub.add_parser("check", help="print the loop consistency report")
    p.add_argument("--max-translation", type=float, default=1e-3,
                   help="tolerated translation residual (default %(default)s)")
    p.add_argument("--max-rotation", type=float, default=0.1,
                   help="tolerated rotation residual in degrees (default %(default)s)")
    _remote(p)
    p.set_defaults(func=lambda a: cmd_check(a, _client))

    p = sub.add_parser("view-frames", help="draw the frame tree (svg, pdf, png; like ROS's "
                       "view_frames)", description="Draw the frame tree top-down with Graphviz "
                       "(Debian package graphviz), each edge labelled with its rate, newest "
                       "stamp, age and buffer length; redundant edges dashed with their "
                       "residual. A .dot output needs no Graphviz.")
    p.add_argument("-o", "--output", default="frames.svg",
                   help="file to write; its suffix picks the format (default %(default)s)")
    p.add_argument("--format", choices=["svg", "pdf", "png", "dot"],
                   help="picture format (default: from the output's suffix)")
    p.add_argument("--store", help="read this store file instead of a running service")
    _remote(p)
    p.set_defaults(func=lambda a: cmd_view_frames(a, _client, _local_graph))

    p = sub.add_parser("load", help="load static frames from a calibration file (YAML/JSON), "
                       "or a robot from a URDF")
    p.add_argument("file", help="the calibration file, .yaml/.yml or .json "
                   "(docs/calibration-file.md), or a robot's .urdf")
    p.add_argument("--name", help="URDF: the robot's name (default: the URDF's, after --prefix)")
    p.add_argument("--prefix", help="URDF: put before every link and joint name")
    p.add_argument("--parent", help="URDF: attach the root link under this frame")
    p.add_argument("--store", help="write to this store (a file or redis://host:port/db) "
                   "instead of a running service")
    p.add_argument("--dry-run", action="store_true",
                   help="print what would change (edges added, changed, unchanged; frames "
                   "added, changed) and change nothing")
    p.add_argument("--progress", action="store_true",
                   help="show a progress bar on stderr (default: only on a terminal, for "
                   "long files)")
    _remote(p)
    p.set_defaults(func=cmd_load)

    p = sub.add_parser("dump", help="write the static frames as a calibration file")
    p.add_argument("--format", choices=["yaml", "json"], default="yaml")
    p.add_argument("-o", "--output", help="file to write (default: standard output)")
    p.add_argument("--store", help="read this store (a file or redis://host:port/db) "
                   "instead of a running service")
    p.add_argument("--progress", action="store_true",
                   help="show a progress bar on stderr (default: only on a terminal)")
    _remote(p)
    p.set_defaults(func=cmd_dump)
    return parser


def _quiet_broken_pipe() -> int:
    """stdout's reader went away (``framegraph lookup ... | head``): end without a word."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's final flush goes nowhere
    except (OSError, ValueError):
        pass
    return 141  # 128 + SIGPIPE, what a shell reports for a tool killed by the signal


def main(argv: list[str] | None = None) -> int:
    if argv is None:  # as the command: skip httpx's own CLI (click, rich...: ~70 ms of CPU)
        sys.modules.setdefault("httpx._main", None)  # type: ignore[arg-type]
    args = build_parser().parse_args(argv)
    args.from_command_line = argv is None
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        return _quiet_broken_pipe()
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
