"""The C write of a robot's joint state (``framegraph._apply.write_joint_state``,
``framegraph/_robot.c``) against the robots' Python path, which stays the reference.

Each test runs the same joint states on two graphs, one with the C write and one with
it switched off (``_apply._robot_write = None``: the Python steps of
``framegraph.robots._write``), and compares everything a user can read: every joint
edge's samples (stamps and matrices, bit for bit), every link's pose, the robot's joint
positions and stamps, the graph's version, and the change records the listeners got.
Where the C write declines (bad input, a stamp older than a joint's), nothing may have
changed and the Python path must answer as it always did.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from robot_files import ARMS, urdf_path

import framegraph._apply as apply_module
from framegraph import FrameGraph
from framegraph.errors import InvalidInputError, JointLimitError, JointNotFoundError
from framegraph.robots import add_robot, robot, set_joint_positions, set_joint_states
from framegraph.store import SQLiteStore

pytestmark = pytest.mark.skipif(apply_module._robot_write is None,
                                reason="built without a C compiler")


class Counted:
    """``_robot_write`` that counts the calls that wrote (not None)."""

    def __init__(self, fn):
        self.fn, self.wrote = fn, 0

    def __call__(self, *args):
        r = self.fn(*args)
        self.wrote += r is not None
        return r


def two_graphs(urdf, monkeypatch, **robot_options):
    """A graph whose writes go through C (its counter) and one whose writes do not."""
    counted = Counted(apply_module._robot_write)
    monkeypatch.setattr(apply_module, "_robot_write", counted)
    graphs = []
    for _ in range(2):
        g = FrameGraph()
        add_robot(g, urdf, name="r", **robot_options)
        records = []
        g.subscribe_changes(lambda version, changes, records=records: records.extend(changes))
        graphs.append((g, records))
    return graphs, counted


def write(g, c_write: bool, monkeypatch, fn, *args, **kwargs):
    with monkeypatch.context() as m:
        if not c_write:
            m.setattr(apply_module, "_robot_write", None)
        return fn(g, *args, **kwargs)


def assert_same(a: FrameGraph, b: FrameGraph, records_a, records_b):
    ra, rb = robot(a, "r"), robot(b, "r")
    assert [(j.name, j.position, j.stamp) for j in ra.joints] == \
        [(j.name, j.position, j.stamp) for j in rb.joints]
    assert a.version == b.version
    for j in ra.joints:
        if j.position is None:
            continue
        sa, sb = a.samples(j.parent, j.child), b.samples(j.parent, j.child)
        assert [s for s, _ in sa] == [s for s, _ in sb]
        for (_, Ta), (_, Tb) in zip(sa, sb, strict=True):
            np.testing.assert_array_equal(Ta.matrix, Tb.matrix)
    for link in ra.links:
        np.testing.assert_array_equal(a.lookup(ra.root, link).transform.matrix,
                                      b.lookup(rb.root, link).transform.matrix)
    assert len(records_a) == len(records_b)
    for x, y in zip(records_a, records_b, strict=True):
        assert (x.parent, x.child, x.stamp_ns, x.kind, x.role) == \
            (y.parent, y.child, y.stamp_ns, y.kind, y.role)
        np.testing.assert_array_equal(x.matrix, y.matrix)


def limits(j) -> tuple[float, float]:
    lo = j.limits.lower if j.limits is not None and j.limits.lower is not None else -3 * math.pi
    hi = j.limits.upper if j.limits is not None and j.limits.upper is not None else 3 * math.pi
    return lo, hi


@pytest.mark.parametrize("name", ARMS)
def test_joint_states_written_in_c_equal_the_python_path(name, monkeypatch):
    """Real arms (mimic joints, prismatic fingers, continuous joints): whole states,
    partial ones, by URDF and by prefixed names, through both entry points."""
    urdf = urdf_path(name).read_text()
    ((g_c, rec_c), (g_py, rec_py)), counted = two_graphs(urdf, monkeypatch, prefix="left_")
    info = robot(g_c, "r")
    leads = [j for j in info.joints if j.position is not None and j.mimic is None]
    rng = np.random.default_rng(sum(map(ord, name)))
    for k in range(12):
        pick = leads if k % 3 else [leads[i] for i in rng.choice(len(leads), 2, replace=False)]
        q = {(j.name if k % 2 else j.urdf_name): float(rng.uniform(*limits(j))) for j in pick}
        fn = set_joint_states if k % 4 == 1 else set_joint_positions
        args = (q, 50.0 + 0.5 * k) if fn is set_joint_states else ("r", q, 50.0 + 0.5 * k)
        for g, c_write in ((g_c, True), (g_py, False)):
            write(g, c_write, monkeypatch, fn, *args)
    assert counted.wrote == 12  # every state written in C on the first graph
    assert_same(g_c, g_py, rec_c, rec_py)


def test_every_bad_input_declines_and_changes_nothing(monkeypatch):
    """A state the C write declines reaches the Python path, which raises its error;
    neither the graph nor the robot has changed."""
    urdf = urdf_path("panda.urdf").read_text()
    ((g, records), _), counted = two_graphs(urdf, monkeypatch)
    set_joint_positions(g, "r", {"panda_joint1": 0.5}, stamp=10.0)
    assert counted.wrote == 1
    before = (g.version, robot(g, "r"), len(records))
    bad = [({"panda_joint1": 0.1, "nope": 0.0}, JointNotFoundError),
           ({"panda_joint1": 9.0}, JointLimitError),
           ({"panda_joint1": math.nan}, InvalidInputError),
           ({"panda_joint1": math.inf}, InvalidInputError),
           ({"panda_joint1": "x"}, InvalidInputError),
           ({"panda_joint8": 0.0}, InvalidInputError),  # a fixed joint
           ({"panda_finger_joint2": 0.01}, InvalidInputError)]  # a mimic joint alone
    for positions, error in bad:
        with pytest.raises(error):
            set_joint_positions(g, "r", positions, stamp=11.0)
    with pytest.raises(InvalidInputError):
        set_joint_positions(g, "r", {"panda_joint1": 0.2}, stamp=math.nan)
    assert (g.version, robot(g, "r"), len(records)) == before
    assert counted.wrote == 1


def test_declined_states_written_by_python_equal_the_reference(monkeypatch):
    """What the C write leaves to Python and Python writes: an older stamp than a
    joint's newest (inserted in order), an int position, a mimic joint named with its
    joint, a single joint of many (numpy's matrices), no joint at all."""
    urdf = urdf_path("panda.urdf").read_text()
    ((g_c, rec_c), (g_py, rec_py)), _ = two_graphs(urdf, monkeypatch)
    states = [({"panda_joint1": 0.5, "panda_joint2": 0.1}, 20.0),
              ({"panda_joint3": 0.25}, 19.5),  # older than the others' newest sample
              ({"panda_joint1": 1}, 21.0),  # an int
              ({"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02}, 22.0),
              ({}, 23.0)]
    for positions, stamp in states:
        for g, c_write in ((g_c, True), (g_py, False)):
            write(g, c_write, monkeypatch, set_joint_positions, "r", positions, stamp)
    assert_same(g_c, g_py, rec_c, rec_py)


def test_a_journal_takes_the_python_path(tmp_path, monkeypatch):
    """With a store every write is journaled: the C write never runs, and the joint
    state is read back after a restart."""
    counted = Counted(apply_module._robot_write)
    monkeypatch.setattr(apply_module, "_robot_write", counted)
    store = SQLiteStore(str(tmp_path / "lab.db"))
    g = FrameGraph(journal=store)
    add_robot(g, urdf_path("panda.urdf").read_text(), name="r")
    set_joint_positions(g, "r", {"panda_joint1": 0.5}, stamp=5.0)
    assert counted.wrote == 0
    assert robot(g, "r").joint("panda_joint1").position == 0.5
    samples = g.samples("panda_link0", "panda_link1")
    store.close()
    store = SQLiteStore(str(tmp_path / "lab.db"))
    g2 = FrameGraph(journal=store)
    g2.apply_changes(store.load())
    (stamp, T), = g2.samples("panda_link0", "panda_link1")[-1:]
    assert stamp == samples[-1][0] == 5 * 10**9
    np.testing.assert_array_equal(T.matrix, samples[-1][1].matrix)
    store.close()
