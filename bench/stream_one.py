"""One arm case of bench/stream.py against a fresh server, with the server's CPU per thread.

    python bench/stream_one.py [--rate 100] [--subs 10] [--seconds 3] [--memory]
                               [--tree DIR] [--py-spy OUT.txt]

Starts ``framegraph serve`` of the source tree ``--tree`` (default: this one; another
tree, e.g. from ``git archive``, needs ``framegraph_service -> api`` linked), warms it up
with one second of the case, then runs the case and prints bench/stream.py's figures and
the user/system CPU of each server thread (Linux ``/proc``), and (with a store) the
disk's floor: a bare SQLite commit loop paced at the same rate. ``--py-spy OUT`` records the
server with py-spy (``--threads``, 1 kHz, raw format: one stack per line) during the case.
Run it alternately on two trees to compare them in the same machine state.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import stream as bs  # noqa: E402  (bench/stream.py; it drops bench/ from sys.path itself)


def threads(pid: int) -> dict[str, tuple[int, int]]:
    """Clock ticks of user and system time per thread of ``pid``."""
    out = {}
    for t in Path(f"/proc/{pid}/task").iterdir():
        try:
            fields = (t / "stat").read_text().rsplit(")", 1)[1].split()
            out[f"{t.name} {(t / 'comm').read_text().strip()}"] = (int(fields[11]),
                                                                  int(fields[12]))
        except OSError:
            pass
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rate", type=float, default=100.0, help="publish messages/s; 0: flat out")
    ap.add_argument("--subs", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--memory", action="store_true", help="a server without a store")
    ap.add_argument("--tree", default=str(bs.ROOT))
    ap.add_argument("--py-spy", dest="spy", default=None)
    args = ap.parse_args()
    store = ":memory:" if args.memory else Path(tempfile.mkdtemp(prefix="fg-one-")) / "s.db"
    proc, url = bs.start(store, root=Path(args.tree).resolve())
    rate = args.rate or None
    try:
        asyncio.run(bs.arm(url, rate, 1.0, args.subs))  # warm-up
        spy = None
        if args.spy:
            exe = Path(sys.executable).with_name("py-spy")  # the venv's (extra "bench")
            spy = subprocess.Popen([str(exe) if exe.exists() else "py-spy", "record",
                                    "-p", str(proc.pid), "-r", "1000",
                                    "--threads", "--nonblocking", "-f", "raw", "-o", args.spy,
                                    "-d", str(int(args.seconds + 2))],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            time.sleep(1.0)
        before = threads(proc.pid)
        r, acks, lat, cpu = asyncio.run(bs.arm(url, rate, args.seconds, args.subs))
        after = threads(proc.pid)
        first = bs.FIRST_RECEIPTS
        print(f"{r:,.0f} samples/s; ack p50 {bs.pct(acks, 50):.2f} ms p99 {bs.pct(acks, 99):.2f} "
              f"max {bs.pct(acks, 100):.2f}; receipt p50 {bs.pct(lat, 50):.2f} p99 "
              f"{bs.pct(lat, 99):.2f} (first {bs.pct(first, 50):.2f} / "
              f"{bs.pct(first, 99):.2f}); server CPU {cpu:.0f} us a message; "
              f"load {bs.loadavg()}")
        tick = 1000 / os.sysconf("SC_CLK_TCK")
        for name, (u, s) in after.items():
            u0, s0 = before.get(name, (0, 0))
            if u > u0 or s > s0:
                print(f"  thread {name}: user {(u - u0) * tick:.0f} ms, system "
                      f"{(s - s0) * tick:.0f} ms")
        if spy is not None:
            spy.wait()
        if not args.memory:  # the disk's floor at this rate, in the same machine state
            _, times = bs.fsync_loop(Path(store).parent / "floor.db", args.seconds, rate)
            print(f"  bare SQLite commit at {args.rate:g}/s: p50 {bs.pct(times, 50):.2f} ms "
                  f"p99 {bs.pct(times, 99):.2f} max {bs.pct(times, 100):.2f}")
    finally:
        proc.terminate()
        proc.wait()


if __name__ == "__main__":
    main()
