"""Streaming joint states to the lab service in REST batches, then looking up the tool.

The arm of ``framegraph serve --demo lab`` has three joints, each a dynamic edge
(``arm_base -> link1 -> link2 -> link3``). A robot driver samples its joints at 50 Hz and
sends them in batches of 10 samples (30 stamped edges, one ``POST /v1/transforms/batch``
each): fewer requests than one per sample, still every sample. Lookups at a sample's stamp
give that sample's forward kinematics; between two samples each joint is interpolated.

Run: ``.venv/bin/python examples/lab_stream_joint_states.py`` (starts its own lab service;
``--url`` talks to a running one)
"""

import time

import numpy as np
from _lab import lab_service, show

from framegraph.client import Client
from framegraph.lab import joint_angles, joint_items

RATE, SAMPLES, PER_BATCH = 50.0, 50, 10

with lab_service(__doc__.splitlines()[0]) as (url, token), Client(url, token=token) as c:
    t0 = round(time.time(), 2)   # stamps on the wall clock: the history is kept behind "now"
    stamps = [t0 + k / RATE for k in range(SAMPLES)]
    angles = [joint_angles(t) for t in stamps]
    sent = 0
    for start in range(0, SAMPLES, PER_BATCH):
        batch = [item for t, q in zip(stamps[start:start + PER_BATCH],
                                      angles[start:start + PER_BATCH], strict=True)
                 for item in joint_items(q, t)]
        c.set_transforms(batch)                  # one atomic batch of 30 stamped edges
        sent += len(batch)
    print(f"samples sent = {sent}")
    print(f"batches = {SAMPLES // PER_BATCH}")
    k = 25
    show("q at sample 25", angles[k], precision=10)
    show("q at sample 26", angles[k + 1], precision=10)
    at = c.lookup("world", "tool", stamps[k])
    print(f"path: {' -> '.join(at.path)}")
    show("T_world_tool at sample 25", at.matrix)
    mid = c.lookup("world", "tool", (stamps[k] + stamps[k + 1]) / 2)
    show("T_world_tool between samples 25 and 26", mid.matrix)
    tip = c.transform_points("world", "tool", np.zeros((1, 3)), stamps[k])
    show("tool tip in world at sample 25", tip[0])
