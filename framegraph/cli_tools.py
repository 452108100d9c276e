"""``framegraph monitor`` (tf2_monitor) and ``framegraph static`` (static_transform_publisher).

Both are wired into :mod:`framegraph.cli`; the functions here do the work.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass

from .errors import InvalidInputError, NoPathError

__all__ = ["EdgeStats", "edge_stats", "chain", "chain_summary", "format_monitor",
           "static_transform", "add_monitor_parser", "add_static_parser"]


# ----------------------------------------------------------------------------- monitor
@dataclass(frozen=True)
class EdgeStats:
    """What ``framegraph monitor`` shows of one edge."""

    parent: str
    child: str
    static: bool
    rate: float | None      # samples per second over the kept history
    delay: float | None     # arrival wall clock minus stamp of the newest sample (s)
    max_delay: float | None  # the worst delay seen while monitoring
    age: float | None       # seconds since the newest sample's stamp
    stale: bool
    redundant: bool = False


def _rate(e: dict) -> float | None:
    first, last, n = e.get("first_stamp"), e.get("last_stamp"), e.get("samples", 0)
    if e.get("static") or n < 2 or first is None or last is None or not last > first:
        return None
    return (n - 1) / (last - first)


def _delays(metrics_text: str | None) -> dict[tuple[str, str], float]:
    """``framegraph_edge_delay_seconds`` of a /metrics text, by (parent, child)."""
    if not metrics_text:
        return {}
    from prometheus_client.parser import text_string_to_metric_families

    out = {}
    for family in text_string_to_metric_families(metrics_text):
        if family.name == "framegraph_edge_delay_seconds":
            for s in family.samples:
                out[(s.labels["parent"], s.labels["child"])] = s.value
    return out


def edge_stats(edges: list[dict], metrics_text: str | None = None,
               worst: dict | None = None) -> list[EdgeStats]:
    """Per edge: rate, delay, age and staleness, from ``GET /transforms`` (and ``/metrics``).

    ``worst`` (updated in place) keeps the largest delay seen per edge across calls.

    Examples
    --------
    >>> e = {"parent": "a", "child": "b", "static": False, "samples": 11,
    ...      "first_stamp": 0.0, "last_stamp": 1.0, "age": 0.5, "stale": False}
    >>> edge_stats([e])[0].rate
    10.0
    """
    delays = _delays(metrics_text)
    worst = {} if worst is None else worst
    out = []
    for e in edges:
        key = (e["parent"], e["child"])
        delay = delays.get(key)
        if delay is not None:
            worst[key] = max(worst.get(key, -math.inf), delay)
        out.append(EdgeStats(e["parent"], e["child"], bool(e.get("static")), _rate(e), delay,
                             worst.get(key), e.get("age"), bool(e.get("stale")),
                             e.get("role") == "redundant"))
    return out


def chain(stats: list[EdgeStats], a: str, b: str) -> list[EdgeStats]:
    """The edges on the path between frames ``a`` and ``b`` (tree edges, either direction).

    Examples
    --------
    >>> s = [EdgeStats("w", "x", True, None, None, None, None, False),
    ...      EdgeStats("w", "y", True, None, None, None, None, False)]
    >>> [(e.parent, e.child) for e in chain(s, "x", "y")]
    [('w', 'x'), ('w', 'y')]
    """
    adjacent: dict[str, list[tuple[str, EdgeStats]]] = {}
    for e in stats:
        if e.redundant:
            continue
        adjacent.setdefault(e.parent, []).append((e.child, e))
        adjacent.setdefault(e.child, []).append((e.parent, e))
    if a not in adjacent and a != b:
        raise NoPathError(f"no frame {a!r} with edges in the graph", target=a, source=b)
    came: dict[str, tuple[str, EdgeStats] | None] = {a: None}
    todo = deque([a])
    while todo and b not in came:
        f = todo.popleft()
        for g, e in adjacent.get(f, []):
            if g not in came:
                came[g] = (f, e)
                todo.append(g)
    if b not in came:
        raise NoPathError(f"no path between {a!r} and {b!r}", target=a, source=b)
    path: list[EdgeStats] = []
    node = b
    while (step := came[node]) is not None:
        node, e = step
        path.append(e)
    return path[::-1]


def chain_summary(edges: list[EdgeStats]) -> dict:
    """A chain's figures: its slowest rate, worst delay and age, and whether any is stale."""
    dynamic = [e for e in edges if not e.static]
    rates = [e.rate for e in dynamic if e.rate is not None]
    delays = [e.delay for e in dynamic if e.delay is not None]
    ages = [e.age for e in dynamic if e.age is not None]
    return {"edges": len(edges), "dynamic": len(dynamic),
            "rate": min(rates) if rates else None,
            "delay": max(delays) if delays else None,
            "age": max(ages) if ages else None,
            "stale": any(e.stale for e in dynamic)}


def _num(value: float | None, fmt: str = "{:.4f}") -> str:
    return "-" if value is None else fmt.format(value)


def format_monitor(stats: list[EdgeStats], pair: tuple[str, str] | None = None) -> str:
    """The monitor's report: one line per edge, and the chain's line for a pair."""
    shown = chain(stats, *pair) if pair else stats
    width = max([len(f"{e.parent} -> {e.child}") for e in shown] + [4])
    head = (f"{'edge':<{width}}  {'rate Hz':>9}  {'delay s':>9}  {'max delay':>9}  "
            f"{'age s':>9}  state")
    lines = [head]
    for e in shown:
        name = f"{e.parent} -> {e.child}"
        if e.static:
            state = "static" + (", redundant" if e.redundant else "")
            lines.append(f"{name:<{width}}  {'-':>9}  {'-':>9}  {'-':>9}  {'-':>9}  {state}")
            continue
        lines.append(f"{name:<{width}}  {_num(e.rate, '{:.2f}'):>9}  {_num(e.delay):>9}  "
                     f"{_num(e.max_delay):>9}  {_num(e.age):>9}  "
                     f"{'STALE' if e.stale else 'ok'}")
    if pair:
        s = chain_summary(shown)
        lines.append(f"chain {pair[0]} -> {pair[1]}: {s['edges']} edges ({s['dynamic']} "
                     f"dynamic), rate {_num(s['rate'], '{:.2f}')} Hz, delay "
                     f"{_num(s['delay'])} s, age {_num(s['age'])} s, "
                     f"{'STALE' if s['stale'] else 'ok'}")
    return "\n".join(lines)


def cmd_monitor(args, client_factory) -> int:
    from .errors import FrameGraphError

    if (args.a is None) != (args.b is None):
        raise InvalidInputError("give two frames A B to monitor their chain, or none for "
                                "every edge")
    pair = (args.a, args.b) if args.a is not None else None
    worst: dict = {}
    rounds = 0
    with client_factory(args) as c:
        while True:
            edges = c.edges_raw()
            metrics_text = None
            if not args.no_delay:
                try:
                    metrics_text = c.metrics()
                except FrameGraphError:  # delays are optional: /metrics may need a token
                    metrics_text = None
            try:
                report = format_monitor(edge_stats(edges, metrics_text, worst), pair)
            except FrameGraphError:
                if args.count and rounds + 1 >= args.count:
                    raise
                report = f"(no path between {args.a!r} and {args.b!r} yet)"
            rounds += 1
            if args.count != 1:
                print(f"--- {time.strftime('%H:%M:%S')} ---")
            print(report, flush=True)
            if args.count and rounds >= args.count:
                return 0
            time.sleep(args.interval)


def add_monitor_parser(sub, remote, positive) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "monitor", help="per edge: rate, delay, age, staleness (like tf2_monitor)",
        description="Watch the edges of a running service, like tf2_monitor. Per dynamic "
        "edge: its rate (samples per second over the history the service keeps), its delay "
        "(arrival time minus the stamp of its newest sample, from GET /metrics), the worst "
        "delay seen while watching, its age (seconds since the newest stamp) and whether it "
        "is stale. With two frames A B: only the edges of the chain between them, and the "
        "chain's figures (slowest rate, worst delay and age, stale if any edge is).")
    p.add_argument("a", nargs="?", metavar="A",
                   help="one end of the chain to watch (omit A and B to watch every edge)")
    p.add_argument("b", nargs="?", metavar="B", help="the other end of the chain")
    p.add_argument("--interval", type=positive, default=1.0,
                   help="seconds between reports (default %(default)s)")
    p.add_argument("--count", type=int, default=0,
                   help="stop after N reports (default: run until Ctrl-C)")
    p.add_argument("--no-delay", action="store_true",
                   help="do not read GET /metrics (no delay column)")
    remote(p)
    return p


# ----------------------------------------------------------------------------- static
def static_transform(values: list[float], *, degrees: bool = False):
    """``x y z qx qy qz qw`` or ``x y z yaw pitch roll`` as a :class:`Transform`.

    As ROS's static_transform_publisher: yaw about z, then pitch about y, then roll
    about x (``R = Rz(yaw) Ry(pitch) Rx(roll)``), in radians unless ``degrees``.

    Examples
    --------
    >>> static_transform([1, 2, 3, 0, 0, 0, 1]).translation.tolist()
    [1.0, 2.0, 3.0]
    >>> static_transform([0, 0, 0, 90, 0, 0], degrees=True).as_rpy(degrees=True).round(6)
    array([ 0.,  0., 90.])
    """
    from .transform import Transform

    if len(values) == 7:
        x, y, z, qx, qy, qz, qw = values
        norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if not norm > 0 or not math.isfinite(norm):
            raise InvalidInputError(f"quaternion [{qx}, {qy}, {qz}, {qw}] has no direction "
                                    "(norm 0 or not finite)", field="quaternion")
        # static_transform_publisher normalises the quaternion it is given
        return Transform.from_quaternion([qx / norm, qy / norm, qz / norm, qw / norm],
                                         [x, y, z])
    if len(values) == 6:
        x, y, z, yaw, pitch, roll = values
        return Transform.from_rpy([roll, pitch, yaw], [x, y, z], degrees=degrees)
    raise InvalidInputError(f"give x y z and then qx qy qz qw (7 numbers) or yaw pitch roll "
                            f"(6 numbers); got {len(values)} numbers", field="values")


def cmd_static(args, client_factory, local_graph) -> int:
    T = static_transform(args.values, degrees=args.degrees)
    if args.store:
        graph, store = local_graph(args.store)
        try:
            graph.set_transform(args.parent, args.child, T, reparent=args.reparent)
        finally:
            store.close()
        where = args.store
    else:
        with client_factory(args) as c:
            c.set_transform(args.parent, args.child, T, reparent=args.reparent)
        where = args.url
    t = T.translation
    q = T.as_quaternion()
    print(f"set {args.parent} -> {args.child}: translation [{t[0]:.6g}, {t[1]:.6g}, "
          f"{t[2]:.6g}], quaternion [x, y, z, w] [{q[0]:.6g}, {q[1]:.6g}, {q[2]:.6g}, "
          f"{q[3]:.6g}] (static, {where})")
    return 0


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def add_static_parser(sub, remote) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "static", help="set one static transform (like static_transform_publisher)",
        description="Set the static edge PARENT -> CHILD to T_PARENT_CHILD, given as "
        "x y z qx qy qz qw (translation in meters, quaternion scalar last, normalised) or "
        "x y z yaw pitch roll (radians, or degrees with --degrees; R = Rz(yaw) Ry(pitch) "
        "Rx(roll), as ROS's static_transform_publisher). Against a running service "
        "(--url) or a store file (--store).",
        epilog="example: framegraph static world camera 0.1 0 1.2 0 1.5708 0")
    p.add_argument("parent", metavar="PARENT", help="the parent frame (T maps CHILD into it)")
    p.add_argument("child", metavar="CHILD", help="the child frame")
    p.add_argument("values", metavar="N", nargs="+", type=_number,
                   help="x y z, then qx qy qz qw or yaw pitch roll")
    p.add_argument("--degrees", action="store_true", help="yaw pitch roll are in degrees")
    p.add_argument("--reparent", action="store_true",
                   help="move CHILD under PARENT if it has another parent")
    p.add_argument("--store", help="write to this store file instead of a running service")
    remote(p)
    return p


if __name__ == "__main__":  # pragma: no cover
    sys.exit("run: framegraph monitor / framegraph static")


def exit_when_stdout_closes() -> None:
    """A follower prints only on change, so a closed pipe (``| head``) would go unnoticed
    until the next change: a daemon thread waits for the pipe's error state instead and
    ends the process as SIGPIPE would (status 141, nothing on stderr)."""
    def watch() -> None:
        try:
            poller = select.poll()
            poller.register(sys.stdout.fileno(), 0)  # POLLERR/POLLHUP are always reported
            while True:
                for _fd, event in poller.poll():
                    if event & (select.POLLERR | select.POLLHUP | select.POLLNVAL):
                        os._exit(141)
        except (OSError, ValueError, AttributeError):  # no poll, or stdout is no fd
            return

    threading.Thread(target=watch, name="stdout-closed", daemon=True).start()
