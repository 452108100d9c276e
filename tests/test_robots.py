"""framegraph.robots: forward kinematics of real robots against yourdfpy, joint states,
prefixes, attachment, mimic joints, limits, errors that change nothing, the store."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from robot_files import ARMS, SMALL_URDF, urdf_path
from scipy.spatial.transform import Rotation

from framegraph import FrameGraph, Transform
from framegraph.errors import (
    ExtrapolationError,
    InvalidInputError,
    InvalidURDFError,
    JointLimitError,
    JointNotFoundError,
    RobotConflictError,
    RobotNotFoundError,
)
from framegraph.robots import (
    add_robot,
    remove_robot,
    robot,
    robots,
    set_joint_positions,
    set_joint_states,
)
from framegraph.store import SQLiteStore

ROBOTS = ARMS + ["pr2.urdf", "baxter.urdf", "tiago.urdf"]  # + mimic multipliers, prismatic


def oracle(name: str):
    """yourdfpy's model of the same file: an independent URDF reader and FK."""
    import yourdfpy

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return yourdfpy.URDF.load(str(urdf_path(name)), load_meshes=False,
                                  build_scene_graph=True, load_collision_meshes=False,
                                  build_collision_scene_graph=False)


def random_configuration(u, rng) -> dict[str, float]:
    """Positions of yourdfpy's actuated joints (mimic joints follow), within the limits."""
    cfg = {}
    for name in u.actuated_joint_names:
        j = u.joint_map[name]
        lim = j.limit
        if j.type == "continuous" or lim is None or lim.lower is None or lim.upper is None:
            lo, hi = -3 * math.pi, 3 * math.pi
        else:
            lo, hi = lim.lower, lim.upper
        cfg[name] = float(rng.uniform(lo, hi))
    return cfg


# ----------------------------------------------------------------------------- kinematics
@pytest.mark.parametrize("name", ROBOTS)
def test_every_link_pose_matches_an_independent_implementation(name):
    u = oracle(name)
    g = FrameGraph()
    info = add_robot(g, urdf_path(name), name="r")
    assert set(info.links) == set(u.link_map)
    rng = np.random.default_rng(sum(map(ord, name)))
    moving = [j for j in info.joints if j.type in ("revolute", "continuous", "prismatic")]
    assert len(moving) >= 6
    for k in range(8):
        cfg = random_configuration(u, rng)
        u.update_cfg(cfg)
        set_joint_positions(g, "r", cfg, stamp=float(k))
        for link in u.link_map:
            expected = u.get_transform(link, u.base_link)   # T_base_link
            got = g.lookup(info.root, link).matrix
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9, err_msg=link)
    # the reported positions are the ones set, mimic joints included
    state = robot(g, "r")
    for j in state.joints:
        if j.mimic is not None:
            lead = state.joint(j.mimic.joint)
            assert j.position == pytest.approx(j.mimic.multiplier * lead.position
                                               + j.mimic.offset, abs=1e-12)
        elif j.name in cfg:
            assert j.position == cfg[j.name]


def test_prismatic_and_mimic_joints_of_a_gripper():
    g = FrameGraph()
    add_robot(g, urdf_path("panda.urdf"))
    set_joint_positions(g, "panda", {"panda_finger_joint1": 0.03}, stamp=1.0)
    hand, left, right = "panda_hand", "panda_leftfinger", "panda_rightfinger"
    # left moves +0.03 along y, its mimic the right one -0.03 (axis 0 -1 0)
    np.testing.assert_allclose(g.lookup(hand, left).transform.translation, [0, 0.03, 0.0584],
                               atol=1e-12)
    np.testing.assert_allclose(g.lookup(hand, right).transform.translation,
                               [0, -0.03, 0.0584], atol=1e-12)
    assert robot(g, "panda").joint("panda_finger_joint2").position == 0.03


@given(axis=st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
           lambda a: np.linalg.norm(a) > 0.1),
       q=st.floats(-10, 10), rpy=st.lists(st.floats(-3, 3), min_size=3, max_size=3))
def test_a_revolute_joint_is_origin_times_rotation_about_its_axis(axis, q, rpy):
    urdf = (f'<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="continuous">'
            f'<parent link="a"/><child link="b"/><origin xyz="1 2 3" rpy="{rpy[0]} {rpy[1]} '
            f'{rpy[2]}"/><axis xyz="{axis[0]} {axis[1]} {axis[2]}"/></joint></robot>')
    g = FrameGraph()
    add_robot(g, urdf)
    set_joint_positions(g, "r", {"j": q}, stamp=1.0)
    a = np.asarray(axis) / np.linalg.norm(axis)
    R = Rotation.from_euler("xyz", rpy).as_matrix() @ Rotation.from_rotvec(q * a).as_matrix()
    m = g.lookup("a", "b").matrix
    np.testing.assert_allclose(m[:3, :3], R, atol=1e-12)
    np.testing.assert_allclose(m[:3, 3], [1, 2, 3], atol=1e-12)


def test_lookups_interpolate_between_joint_states():
    g = FrameGraph()
    add_robot(g, SMALL_URDF)
    set_joint_positions(g, "two_link", {"shoulder": 0.2}, stamp=10.0)
    set_joint_positions(g, "two_link", {"shoulder": 1.0}, stamp=12.0)
    mid = g.lookup("base", "tool", time=11.0)
    expected = np.array([math.cos(0.6), math.sin(0.6), 0.5])   # the tool at q = 0.6
    np.testing.assert_allclose(mid.transform.translation, expected, atol=1e-12)
    assert g.lookup("base", "tool").time == 12.0
    with pytest.raises(ExtrapolationError):
        g.lookup("base", "tool", time=13.0)


def test_joints_start_at_zero_or_at_the_initial_state():
    g = FrameGraph()
    info = add_robot(g, SMALL_URDF)
    assert [j.position for j in info.joints] == [0.0, None]
    np.testing.assert_allclose(g.lookup("base", "tool").transform.translation, [1, 0, 0.5])
    g2 = FrameGraph()
    add_robot(g2, SMALL_URDF, initial={"shoulder": math.pi / 2})
    np.testing.assert_allclose(g2.lookup("base", "tool").transform.translation, [0, 1, 0.5],
                               atol=1e-12)
    with pytest.raises(JointLimitError):
        add_robot(FrameGraph(), SMALL_URDF, initial={"shoulder": 2.5})


def test_graph_methods_delegate():
    g = FrameGraph()
    info = g.add_robot(SMALL_URDF, prefix="x/")
    g.set_joint_positions(info.name, {"x/shoulder": 0.5}, stamp=3.0)
    assert g.robot("x/two_link").joint("shoulder").position == 0.5
    assert [r.name for r in g.robots()] == ["x/two_link"]
    g.remove_robot("x/two_link")
    assert g.robots() == [] and len(g) == 0


# ----------------------------------------------------------------------------- many robots
def test_two_arms_of_one_model_with_prefixes_attached_to_a_world():
    g = FrameGraph()
    g.add_frame("world")
    ur5 = urdf_path("ur5_robot.urdf")
    left = add_robot(g, ur5, prefix="left/", parent="world",
                     transform=Transform.from_translation([0, 0.5, 0]))
    right = add_robot(g, ur5, prefix="right/", parent="world",
                      transform=Transform.from_translation([0, -0.5, 0]))
    assert (left.name, right.name) == ("left/ur5", "right/ur5")
    assert left.root == "left/world" and right.joints[1].name == "right/shoulder_pan_joint"
    moved = set_joint_states(g, {"left/shoulder_pan_joint": 0.5, "right/elbow_joint": -1.0},
                             stamp=5.0)
    assert sorted(moved) == ["left/ur5", "right/ur5"]
    u = oracle("ur5_robot.urdf")
    for prefix, cfg, y in (("left/", {"shoulder_pan_joint": 0.5}, 0.5),
                           ("right/", {"elbow_joint": -1.0}, -0.5)):
        u.update_cfg({**dict.fromkeys(u.actuated_joint_names, 0.0), **cfg})
        expected = np.array(u.get_transform("ee_link", u.base_link))
        expected[1, 3] += y
        np.testing.assert_allclose(g.lookup("world", prefix + "ee_link").matrix, expected,
                                   atol=1e-9)
    # URDF names are ambiguous between the two arms; unique ones work without a prefix
    with pytest.raises(JointNotFoundError, match="name it with the robot's prefix"):
        set_joint_states(g, {"elbow_joint": 0.1})
    g.add_frame("table")
    add_robot(g, SMALL_URDF, parent="table")
    assert set_joint_states(g, {"shoulder": 0.1}, stamp=6.0) == ["two_link"]
    # the arms see each other through the world
    assert g.lookup("left/ee_link", "right/ee_link").path[0] == "left/ee_link"
    assert [r.name for r in robots(g)] == ["left/ur5", "right/ur5", "two_link"]


def test_conflicts_change_nothing():
    g = FrameGraph()
    add_robot(g, SMALL_URDF)
    before = (g.version, len(g), g.edge_count)
    with pytest.raises(RobotConflictError, match="named 'two_link'"):
        add_robot(g, SMALL_URDF)
    renamed = SMALL_URDF.replace('"shoulder"', '"s2"').replace('"wrist"', '"w2"')
    with pytest.raises(RobotConflictError, match="frame 'upper'"):
        add_robot(g, renamed, name="other")
    with pytest.raises(RobotConflictError, match="joint names"):
        add_robot(g, SMALL_URDF.replace('link name="', 'link name="p_').replace(
            'link="', 'link="p_'), name="other")
    assert (g.version, len(g), g.edge_count) == before


def test_a_root_that_exists_is_attached_to_and_stays():
    g = FrameGraph()
    g.set_transform("odom", "base", Transform.from_translation([2, 0, 0]), stamp=1.0)
    add_robot(g, SMALL_URDF, stamp=1.0)
    np.testing.assert_allclose(g.lookup("odom", "tool").transform.translation, [3, 0, 0.5])
    remove_robot(g, "two_link")
    assert sorted(f.name for f in g.frames()) == ["base", "odom"]
    assert g.edge("odom", "base").samples == 1


def test_floating_joints_are_ordinary_dynamic_edges():
    urdf = ('<robot name="r"><link name="world"/><link name="body"/><joint name="free" '
            'type="floating"><parent link="world"/><child link="body"/></joint></robot>')
    g = FrameGraph()
    info = add_robot(g, urdf)
    assert info.joints[0].position is None and not g.edge("world", "body").static
    g.set_transform("world", "body", Transform.from_translation([1, 2, 3]), stamp=4.0)
    np.testing.assert_allclose(g.lookup("world", "body").transform.translation, [1, 2, 3])
    with pytest.raises(InvalidInputError, match="floating: it has no position"):
        set_joint_positions(g, "r", {"free": 1.0})


# ----------------------------------------------------------------------------- bad input
def test_bad_joint_states_name_what_is_wrong_and_change_nothing():
    g = FrameGraph()
    add_robot(g, urdf_path("panda.urdf"))
    set_joint_positions(g, "panda", {"panda_joint1": 0.1}, stamp=1.0)
    before = (g.version, robot(g, "panda"))
    with pytest.raises(JointNotFoundError) as info:
        set_joint_positions(g, "panda", {"panda_joint1": 0.2, "elbow": 1, "wrist": 2})
    assert info.value.details["joints"] == ["elbow", "wrist"] and "'elbow'" in info.value.message
    with pytest.raises(JointLimitError) as info:
        set_joint_positions(g, "panda", {"panda_joint2": 0.0, "panda_joint4": 0.5})
    assert info.value.details["joint"] == "panda_joint4"
    assert info.value.details["lower"] == -3.0718 and info.value.details["upper"] == -0.0698
    with pytest.raises(InvalidInputError, match="fixed: it has no position"):
        set_joint_positions(g, "panda", {"panda_joint8": 0.0})
    with pytest.raises(InvalidInputError, match="finite"):
        set_joint_positions(g, "panda", {"panda_joint1": float("nan")})
    with pytest.raises(InvalidInputError, match="mimics 'panda_finger_joint1'"):
        set_joint_positions(g, "panda", {"panda_finger_joint2": 0.01})
    with pytest.raises(InvalidInputError, match="stamp"):
        set_joint_positions(g, "panda", {"panda_joint1": 0.2}, stamp=float("inf"))
    with pytest.raises(RobotNotFoundError, match="no robot 'ur5'"):
        set_joint_positions(g, "ur5", {"panda_joint1": 0.2})
    assert (g.version, robot(g, "panda")) == before


def test_joints_not_named_hold_their_position_at_the_new_stamp():
    g = FrameGraph()
    add_robot(g, urdf_path("ur5_robot.urdf"))
    set_joint_positions(g, "ur5", {"elbow_joint": 0.5}, stamp=100.0)
    set_joint_positions(g, "ur5", {"wrist_1_joint": 0.25}, stamp=200.0)
    res = g.lookup("base_link", "ee_link")
    assert res.time == 200.0
    r = robot(g, "ur5")
    assert r.joint("elbow_joint").position == 0.5 and r.joint("elbow_joint").stamp == 200.0
    u = oracle("ur5_robot.urdf")
    u.update_cfg({**dict.fromkeys(u.actuated_joint_names, 0.0), "elbow_joint": 0.5,
                  "wrist_1_joint": 0.25})
    np.testing.assert_allclose(res.matrix, u.get_transform("ee_link", "base_link"), atol=1e-9)


def test_a_joint_state_is_one_write_with_or_without_a_journal(tmp_path):
    # every joint's sample (the named ones, and those held at the stamp) in one version and
    # one notification; the same records, in the store too, when the graph has a journal
    for journal in (None, SQLiteStore(str(tmp_path / "s.db"))):
        g = FrameGraph(journal=journal)
        add_robot(g, urdf_path("ur5_robot.urdf"))
        batches = []
        g.subscribe_changes(lambda v, changes: batches.append((v, changes)))  # noqa: B023
        before = g.version
        set_joint_positions(g, "ur5", {"elbow_joint": 0.5, "wrist_1_joint": -0.25}, 100.0)
        assert g.version == before + 1 and len(batches) == 1
        joints = [j for j in robot(g, "ur5").joints if j.position is not None]
        assert len(joints) == 6
        assert sorted((c.parent, c.child, c.stamp_ns) for c in batches[0][1]) == sorted(
            (j.parent, j.child, 100_000_000_000) for j in joints)
        if journal is not None:  # the journal holds the same samples
            stored = [c for c in journal.load() if getattr(c, "stamp_ns", None) == 100 * 10**9]
            assert sorted((c.parent, c.child) for c in stored) == sorted(
                (j.parent, j.child) for j in joints)
            journal.close()


def test_an_older_joint_state_does_not_become_the_current_position():
    g = FrameGraph()
    add_robot(g, SMALL_URDF)
    set_joint_positions(g, "two_link", {"shoulder": 0.5}, stamp=10.0)
    set_joint_positions(g, "two_link", {"shoulder": 0.1}, stamp=9.0)  # late, goes in history
    j = robot(g, "two_link").joint("shoulder")
    assert (j.position, j.stamp) == (0.5, 10.0)
    assert g.edge("base", "upper").samples == 3


def test_bad_urdf_and_options_change_nothing():
    g = FrameGraph()
    with pytest.raises(InvalidURDFError):
        add_robot(g, "<robot name='r'><link name='a b'/></robot>")  # not a frame name
    with pytest.raises(InvalidInputError, match="robot name"):
        add_robot(g, SMALL_URDF, name="no spaces")
    with pytest.raises(InvalidInputError, match="transform needs parent"):
        add_robot(g, SMALL_URDF, transform=np.eye(4))
    with pytest.raises(InvalidInputError, match="parent 'base' is a link"):
        add_robot(g, SMALL_URDF, parent="base")
    with pytest.raises(InvalidInputError, match="stamp"):
        add_robot(g, SMALL_URDF, stamp=float("nan"))
    assert len(g) == 0 and robots(g) == []


def test_remove_robot_removes_its_frames_and_edges():
    g = FrameGraph()
    g.add_frame("world")
    add_robot(g, urdf_path("panda.urdf"), parent="world")
    remove_robot(g, "panda")
    assert [f.name for f in g.frames()] == ["world"] and g.edge_count == 0
    with pytest.raises(RobotNotFoundError):
        remove_robot(g, "panda")


# ----------------------------------------------------------------------------- the store
# (robots through a restart, on every store: tests/test_store.py)
def test_a_store_of_schema_1_without_a_robots_table_still_loads(tmp_path):
    import sqlite3

    path = tmp_path / "old.db"
    SQLiteStore(str(path)).close()
    db = sqlite3.connect(path)
    db.execute("DROP TABLE robots")  # as written before robots existed
    db.commit()
    db.close()
    store = SQLiteStore(str(path))
    assert store.load() == []
    g = FrameGraph(journal=store)
    add_robot(g, SMALL_URDF)
    assert [type(c).__name__ for c in store.load()][-1] == "AddRobot"
    store.close()


def test_the_readme_robot_example_runs_and_its_comments_hold():
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = next(b for b in re.findall(r"```python\n(.*?)```", readme, flags=re.S)
                 if "add_robot" in b)
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)  # noqa: S102 - our own README
    g = scope["g"]
    assert g.lookup("world", "tool").time == 10.0
    assert robot(g, "arm").joint("elbow").position == 0.5
    np.testing.assert_allclose(g.lookup("world", "tool").transform.translation, [1, 0, 0.5])


def test_a_robot_whose_frames_were_cleared_says_so():
    g = FrameGraph()
    add_robot(g, SMALL_URDF)
    g.clear()
    with pytest.raises(RobotNotFoundError, match="lost its root frame 'base'"):
        set_joint_positions(g, "two_link", {"shoulder": 0.1})
    assert len(g) == 0
    remove_robot(g, "two_link")
    assert robots(g) == []


_JOINT = st.fixed_dictionaries({
    "type": st.sampled_from(["revolute", "continuous", "prismatic", "fixed"]),
    "xyz": st.lists(st.floats(-2, 2), min_size=3, max_size=3),
    "rpy": st.lists(st.floats(-3.1, 3.1), min_size=3, max_size=3),
    "axis": st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
        lambda a: np.linalg.norm(a) > 0.2),
    "q": st.floats(-3, 3),
    "mimic": st.booleans(),
})


@given(st.lists(_JOINT, min_size=1, max_size=8))
def test_random_chains_match_the_composed_product(joints):
    """Every link of a random chain against ``prod origin_i @ motion_i`` built with scipy."""
    parts, positions = [], {}
    for i, j in enumerate(joints):
        mimic = ""
        if j["mimic"] and i > 0 and joints[0]["type"] != "fixed" and j["type"] != "fixed":
            mimic = '<mimic joint="j0" multiplier="-0.5" offset="0.25"/>'
        parts.append(
            f'<link name="l{i + 1}"/><joint name="j{i}" type="{j["type"]}"><parent link="l{i}"/>'
            f'<child link="l{i + 1}"/><origin xyz="{" ".join(map(repr, j["xyz"]))}" '
            f'rpy="{" ".join(map(repr, j["rpy"]))}"/><axis xyz="{" ".join(map(repr, j["axis"]))}"'
            f'/>{mimic}</joint>')
        if j["type"] != "fixed" and not mimic:
            positions[f"j{i}"] = j["q"]
    g = FrameGraph()
    add_robot(g, '<robot name="chain"><link name="l0"/>' + "".join(parts) + "</robot>")
    if positions:
        set_joint_positions(g, "chain", positions, stamp=1.0)
    T = np.eye(4)
    for i, j in enumerate(joints):
        origin = np.eye(4)
        origin[:3, :3] = Rotation.from_euler("xyz", j["rpy"]).as_matrix()
        origin[:3, 3] = j["xyz"]
        q = positions.get(f"j{i}")
        if q is None and j["type"] != "fixed":  # a mimic of j0
            q = -0.5 * positions["j0"] + 0.25
        a = np.asarray(j["axis"]) / np.linalg.norm(j["axis"])
        motion = np.eye(4)
        if j["type"] == "prismatic":
            motion[:3, 3] = q * a
        elif j["type"] != "fixed":
            motion[:3, :3] = Rotation.from_rotvec(q * a).as_matrix()
        T = T @ origin @ motion
        np.testing.assert_allclose(g.lookup("l0", f"l{i + 1}").matrix, T, atol=1e-9)


def test_joint_states_give_the_same_poses_with_and_without_the_c_joint_samples(monkeypatch):
    """A joint state of a whole arm becomes rotation-and-translation samples built in C
    (``framegraph._ckernels.joint_poses``, ``JointSample``); without the C build it goes
    through 4x4 matrices. Both give every link the same pose, and the same history."""
    import framegraph._kinematics as kinematics_module

    if kinematics_module._joint_poses_c is None:
        pytest.skip("built without a C compiler")
    urdf = urdf_path("panda.urdf").read_text()
    rng = np.random.default_rng(5)
    graphs = []
    for c_build in (True, False):
        with monkeypatch.context() as m:
            if not c_build:
                m.setattr(kinematics_module, "_joint_poses_c", None)
            g = FrameGraph()
            info = add_robot(g, urdf)
            arm = [j for j in info.joints if j.type == "revolute"]
            rng = np.random.default_rng(5)
            for k in range(5):
                q = {j.name: float(rng.uniform(j.limits.lower, j.limits.upper)) for j in arm}
                set_joint_positions(g, "panda", q, stamp=100.0 + k)
        graphs.append(g)
    fast, slow = graphs
    for link in ("panda_link3", "panda_hand", "panda_leftfinger"):
        for t in (None, 102.0, 102.25, 103.7):
            a, b = fast.lookup("panda_link0", link, t), slow.lookup("panda_link0", link, t)
            assert a.time_ns == b.time_ns
            np.testing.assert_allclose(a.transform.matrix, b.transform.matrix, atol=1e-14)
    (sa, Ta), (sb, Tb) = fast.samples("panda_link3", "panda_link4")[-1], \
        slow.samples("panda_link3", "panda_link4")[-1]
    assert sa == sb and np.allclose(Ta.matrix, Tb.matrix, atol=1e-14)
    assert fast.edge("panda_link3", "panda_link4").samples == 5  # (the start at 0: too old)


def test_change_listeners_get_each_joint_samples_matrix():
    """A joint state on the fast path (no journal) notifies one SetEdge per joint sample
    whose matrix is the sample's (a JointSample builds its matrix when the record needs it)."""
    g = FrameGraph()
    add_robot(g, urdf_path("panda.urdf").read_text())
    records = []
    g.subscribe_changes(lambda version, changes: records.extend(changes))
    set_joint_positions(g, "panda", {"panda_joint1": 0.5, "panda_joint2": -0.3}, stamp=10.0)
    assert len(records) == 9  # the 7 arm joints and the 2 finger joints, one stamp
    for r in records:
        stamp_ns, T = g.samples(r.parent, r.child)[-1]
        assert r.stamp_ns == stamp_ns == 10 * 10**9
        np.testing.assert_array_equal(r.matrix, T.matrix)
    m = g.lookup("panda_link0", "panda_link1").transform.matrix
    np.testing.assert_allclose(m[:2, :2], [[np.cos(0.5), -np.sin(0.5)], [np.sin(0.5),
                                                                        np.cos(0.5)]],
                               atol=1e-15)
