"""The lab demo (framegraph/lab.py): its frames, its redundant calibration, its joint playback,
and ``framegraph serve --demo lab`` / ``--demo notes`` / ``--demo``."""

from __future__ import annotations

import inspect
import time

import httpx
import numpy as np
import pytest
from api_helpers import make_client, running_server
from hypothesis import given
from hypothesis import strategies as st

from framegraph import FrameGraph
from framegraph.demo import demo_edges
from framegraph.lab import (
    CALIBRATION_ERROR,
    JOINT_EDGES,
    JointPlayer,
    joint_angles,
    joint_items,
    lab_edges,
    load_lab,
)

LAB_FRAMES = {"world", "table", "marker", "table_camera", "table_camera_image", "arm_mount",
              "arm_base", "link1", "link2", "link3", "tool", "hand_camera",
              "hand_camera_image"}


def test_lab_frames_and_the_redundant_loop():
    g = load_lab(FrameGraph(), now=5.0)
    assert {f.name for f in g.frames()} == LAB_FRAMES
    (loop,) = g.check_consistency()
    assert set(loop.frames) == {"world", "table", "table_camera", "arm_base", "arm_mount"}
    assert loop.rotation_error_deg == pytest.approx(CALIBRATION_ERROR[1], abs=1e-9)
    assert 0 < loop.translation_error < 1e-3
    for parent, child in JOINT_EDGES:
        e = g.edge(parent, child)
        assert not e.static and e.last_stamp == 5.0


def test_redundant_role_is_passed_only_where_the_graph_has_it():
    g = load_lab(FrameGraph(), now=0.0)
    e = g.edge("arm_base", "table_camera")
    if "role" in inspect.signature(FrameGraph.set_transform).parameters:
        assert e.role == "redundant"
    else:
        assert {"table", "arm_base"} <= set(g.frame("table_camera").parents)


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_joint_items_are_the_joint_rotations(t):
    q = joint_angles(t)
    assert np.all(np.abs(q) < 1.3)
    for item, angle in zip(joint_items(q, t), q, strict=True):
        T = item["transform"]
        assert item["stamp"] == t
        # a rotation by |angle| about the joint's axis: trace = 1 + 2 cos(angle)
        assert np.trace(T.matrix[:3, :3]) == pytest.approx(1 + 2 * np.cos(angle), abs=1e-9)


def test_player_publishes_stamped_samples_and_stops():
    g = load_lab(FrameGraph())
    before = g.edge("arm_base", "link1").samples
    with JointPlayer(g, rate=200.0) as p:
        while p.ticks < 5:
            time.sleep(0.01)
    ticks = p.ticks
    assert g.edge("arm_base", "link1").samples >= min(before + ticks, 1000)
    time.sleep(0.05)
    assert p.ticks == ticks              # stopped: no more ticks
    with pytest.raises(ValueError, match="rate"):
        JointPlayer(g, rate=0)


def test_demo_settings_notes_and_lab():
    with make_client(demo=True) as c:
        names = {f["name"] for f in c.get("/frames").json()["frames"]}
    assert names == {n for e in demo_edges() for n in e[:2]}
    with make_client(demo="lab", demo_motion=False) as c:
        names = {f["name"] for f in c.get("/frames").json()["frames"]}
    assert names == LAB_FRAMES
    assert {n for e in lab_edges() for n in e[:2]} <= LAB_FRAMES


@pytest.mark.server
def test_serve_demo_lab_plays_joint_motion(tmp_path):
    with running_server(tmp_path, store=":memory:", args=("--demo", "lab")) as url:
        def samples():
            r = httpx.get(f"{url}/v1/transforms", params={"parent": "link1", "child": "link2"})
            return r.json()
        first = samples()
        deadline = time.monotonic() + 30
        while samples()["last_stamp"] == first["last_stamp"]:
            assert time.monotonic() < deadline, "no joint sample was played"
            time.sleep(0.05)
        later = samples()
        assert later["last_stamp"] > first["last_stamp"] and not later["static"]
        r = httpx.get(f"{url}/v1/lookup", params={"target": "world", "source": "hand_camera"})
        assert r.status_code == 200 and r.json()["time"] is not None


@pytest.mark.server
def test_serve_bare_demo_is_the_notes(tmp_path):
    with running_server(tmp_path, store=":memory:", demo=True) as url:
        names = {f["name"] for f in httpx.get(f"{url}/frames").json()["frames"]}
    assert names == {n for e in demo_edges() for n in e[:2]}
