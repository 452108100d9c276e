"""The table of issue 10's workloads for ``bench/graph.py``: each row against its target.

The rows come from ``bench/_graph_robot.py`` (its cases and the points), and five from
``bench/graph.py``'s own cases (new and repeated pairs in the 1,000- and 10,000-frame
trees, the interpolated chain), which issue 10 holds to tighter targets than that
bench's own verdicts.
"""

from __future__ import annotations

import os

# targets (issue 10, section 2)
ARM_VS_TF2 = 1.0
LEAF_VS_TF2 = 1.5
BUILD_VS_TF2 = 2.0
COLD_VS_TF2 = 1.0
WARM_VS_TF2 = 0.1
INTERP_VS_TF2 = 0.8
MISSING_US = 50.0
POINTS_VS_COPY = 1.5


def _ratio(a, b):
    return None if a is None or b is None or b == 0 else a / b


def _num(v, digits=2):
    return "-" if v is None else f"{v:,.{digits}f}"


def report(classic, live, points, cache_bytes, on="mean") -> list[tuple]:
    """Print issue 10's table; return its verdicts ``(verdict, workload, value, goal)``.

    ``on="median"``: the timed rows' verdicts use the ratio of single-operation medians
    (steadier than the means when other processes take the CPU), else the ratio of means.
    """
    by_group = {r["group"]: r for r in [*classic, *live]}
    lines = []  # workload, unit, framegraph, reference, ref name, ratio, ratio of medians,
    #             goal, ok (None: not measured)

    def timed(group, label, limit):
        r = by_group.get(group)
        if r is None:
            return
        fg_t, tf_t = r["framegraph"], r["tf2"]
        mean = _ratio(fg_t["mean_us"], tf_t["mean_us"] if tf_t else None)
        med = _ratio(fg_t["median_us"], tf_t["median_us"] if tf_t else None)
        judged = med if on == "median" and med is not None else mean
        lines.append((label or r["name"], "us/op", fg_t["mean_us"],
                      tf_t["mean_us"] if tf_t else None, "tf2", mean, med,
                      f"<= {limit:g}x tf2", None if judged is None else judged <= limit))

    timed("arm-links", None, ARM_VS_TF2)
    timed("arm-joints", None, ARM_VS_TF2)
    timed("leaf1000", None, LEAF_VS_TF2)
    timed("leaf10000", None, LEAF_VS_TF2)
    timed("build", None, BUILD_VS_TF2)
    timed("tree1000-cold", "new random pairs, 1,000-frame static tree", COLD_VS_TF2)
    timed("tree10000-cold", "new random pairs, 10,000-frame static tree", COLD_VS_TF2)
    timed("tree1000", "repeated pairs, 1,000-frame static tree", WARM_VS_TF2)
    timed("tree10000", "repeated pairs, 10,000-frame static tree", WARM_VS_TF2)
    timed("interp", "interpolated lookups, 10-hop chain x 200 samples", INTERP_VS_TF2)
    miss = by_group.get("missing")
    if miss:
        us = miss["framegraph"]["mean_us"]
        lines.append((miss["name"], "us/op", us, miss["tf2"]["mean_us"] if miss["tf2"] else None,
                      "tf2", _ratio(us, miss["tf2"]["mean_us"] if miss["tf2"] else None),
                      None, f"<= {MISSING_US:g} us", us <= MISSING_US))
    mems = [by_group[g] for g in ("memory-static", "memory-dynamic") if g in by_group]
    for mem in mems:
        grow = mem["fg_extra"]["rss_growth_mb"]
        tf_grow = mem["tf2_extra"].get("rss_growth_mb")
        bound = cache_bytes / 2**20
        lines.append((mem["name"], "MiB", grow, tf_grow, "tf2", None, None,
                      f"<= {bound:g} MiB", grow <= bound))
    if points:
        ms = points["ms"]
        for key, label in (("apply", "Transform.apply"),
                           ("transform_points", "FrameGraph.transform_points")):
            r = _ratio(ms[key], ms["copy"])
            lines.append((f"{points['n']:,} points, {label}", "ms", ms[key], ms["copy"],
                          "copy", r, None, f"<= {POINTS_VS_COPY:g}x copy",
                          r <= POINTS_VS_COPY))

    print("issue 10 workloads (same data for framegraph and tf2, one run; ratio = framegraph "
          "/ reference, of the means per operation; 'med' = ratio of single-operation "
          f"medians; verdict on the {'medians' if on == 'median' else 'means'})")
    head = (f"{'workload':<62} {'unit':>6} {'framegraph':>11} {'reference':>10} {'ref':>4} "
            f"{'ratio':>7} {'med':>6}  {'target':<14} verdict")
    print(head)
    print("-" * len(head))
    verdicts = []
    for label, unit, ours, ref, ref_name, r, med, goal, ok in lines:
        verdict = "n/a " if ok is None else ("PASS" if ok else "MISS")
        absolute = goal.endswith(("us", "MiB"))  # a bound on the value, not on a ratio
        verdicts.append((verdict, label, ours if absolute else (
            med if on == "median" and med is not None else r), goal))
        print(f"{label:<62} {unit:>6} {_num(ours):>11} {_num(ref):>10} {ref_name:>4} "
              f"{'-' if r is None else f'{r:.2f}x':>7} {'-' if med is None else f'{med:.2f}x':>6}"
              f"  {goal:<14} {verdict}")
    notes = []
    if miss:
        notes.append(f"missing frame: framegraph raised {miss['fg_extra'].get('raised')}, "
                     f"tf2 {miss['tf2_extra'].get('raised')}")
    for mem in mems:
        fe, te = mem["fg_extra"], mem["tf2_extra"]
        passed = (f"cache_bytes={fe['cache_bytes']:,} passed" if fe.get("cache_bytes")
                  else "no cache_bytes= in this FrameGraph: nothing passed")
        tf_t = mem["tf2"]["mean_us"] if mem["tf2"] else None
        notes.append(f"{mem['group']}: {passed}; RSS before {fe['rss_before_mb']:.0f} MiB "
                     f"(framegraph), {_num(te.get('rss_before_mb'), 0)} MiB (tf2); lookup "
                     f"{mem['framegraph']['mean_us']:.1f} us (framegraph) vs {_num(tf_t, 1)} us "
                     f"(tf2) per new pair; framegraph peak RSS {fe['peak_mb']:.0f} MiB")
    if points:
        notes.append(f"points: median of {points['rounds']} interleaved rounds; "
                     f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', '(unset)')}")
    for n in notes:
        print(f"  {n}")
    misses = sum(v == "MISS" for v, *_ in verdicts)
    measured = sum(v != "n/a " for v, *_ in verdicts)
    print(f"issue 10: {measured - misses} of {measured} targets met, {misses} missed")
    return verdicts
