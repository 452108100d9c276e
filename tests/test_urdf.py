"""framegraph.urdf: the kinematic subset of real URDFs, broken URDFs, hostile XML."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from robot_files import SMALL_URDF, urdf_path
from scipy.spatial.transform import Rotation

from framegraph.errors import InvalidInputError, InvalidURDFError
from framegraph.urdf import MAX_URDF_BYTES, origin_matrix, parse_urdf


def robot(body: str, name: str = "r") -> str:
    return f'<robot name="{name}">{body}</robot>'


def joint(name, parent, child, jtype="revolute", extra=""):
    return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/>'
            f'<child link="{child}"/>{extra}</joint>')


LINKS = '<link name="a"/><link name="b"/><link name="c"/>'


# ----------------------------------------------------------------------------- real files
def test_a_real_arm_reads_with_its_limits_and_mesh_references_ignored():
    d = parse_urdf(urdf_path("panda.urdf"))
    assert d.name == "panda" and d.root == "panda_link0"
    types = [j.type for j in d.joints]
    assert types.count("revolute") == 7 and types.count("prismatic") == 2
    finger2 = d.joint("panda_finger_joint2")
    assert finger2.mimic is not None and finger2.mimic.joint == "panda_finger_joint1"
    assert finger2.mimic.multiplier == 1.0 and finger2.mimic.offset == 0.0
    assert finger2.axis == (0.0, -1.0, 0.0)
    assert (finger2.limits.lower, finger2.limits.upper) == (0.0, 0.04)
    j1 = d.joint("panda_joint1")
    assert j1.limits.lower == pytest.approx(-2.8973) and j1.limits.effort == 87.0


def test_mimic_multipliers_and_offsets_are_read():
    d = parse_urdf(urdf_path("pr2.urdf"))
    mimics = [j for j in d.joints if j.mimic is not None]
    assert len(mimics) >= 4
    assert any(j.mimic.multiplier != 1.0 for j in mimics)


def test_joints_come_parents_first():
    d = parse_urdf(urdf_path("tiago.urdf"))
    seen = {d.root}
    for j in d.joints:
        assert j.parent in seen, j.name
        seen.add(j.child)
    assert seen == set(d.links)


def test_small_description_and_defaults():
    d = parse_urdf(SMALL_URDF)
    assert d.links == ("base", "upper", "tool")
    wrist = d.joint("wrist")
    assert wrist.type == "fixed" and wrist.limits is None
    np.testing.assert_array_equal(wrist.origin[:3, 3], [1, 0, 0])
    bare = parse_urdf(robot('<link name="a"/><link name="b"/>' + joint("j", "a", "b")))
    assert bare.joints[0].axis == (1.0, 0.0, 0.0)  # URDF's default axis
    np.testing.assert_array_equal(bare.joints[0].origin, np.eye(4))


def test_axis_is_normalised():
    d = parse_urdf(robot('<link name="a"/><link name="b"/>' +
                         joint("j", "a", "b", extra='<axis xyz="0 0 2"/>')))
    assert d.joints[0].axis == (0.0, 0.0, 1.0)


@given(st.lists(st.floats(-math.pi, math.pi), min_size=3, max_size=3),
       st.lists(st.floats(-10, 10), min_size=3, max_size=3))
def test_origin_rpy_is_fixed_axis_roll_pitch_yaw(rpy, xyz):
    m = origin_matrix(xyz, rpy)
    expected = Rotation.from_euler("xyz", rpy).as_matrix()  # extrinsic x, y, z = Rz Ry Rx
    np.testing.assert_allclose(m[:3, :3], expected, atol=1e-12)
    np.testing.assert_array_equal(m[:3, 3], xyz)
    assert not m.flags.writeable


# ----------------------------------------------------------------------------- broken URDFs
@pytest.mark.parametrize("body, element, words", [
    (LINKS + joint("j1", "a", "nope"), "joint 'j1'", "'nope' is not a <link>"),
    (LINKS + joint("j1", "a", "b") + joint("j2", "c", "b"), "joint 'j2'", "two parents"),
    (LINKS + joint("j1", "a", "b") + joint("j2", "b", "c") + joint("j3", "c", "b"),
     "joint 'j3'", "two parents"),
    ('<link name="a"/><link name="b"/>' + joint("j1", "a", "b") + joint("j2", "b", "a"),
     "joint 'j1'", "form a cycle"),
    (LINKS + joint("j1", "a", "b", extra='<axis xyz="0 0 0"/>'), "joint 'j1' <axis>", "zero"),
    (LINKS + joint("j1", "a", "b", extra='<axis xyz="0 1"/>'), "joint 'j1' <axis>", "3 finite"),
    (LINKS + joint("j1", "a", "b", extra='<origin xyz="0 0 nan"/>'), "joint 'j1' <origin>",
     "3 finite"),
    (LINKS + joint("j1", "a", "b", extra='<origin rpy="${pi/2} 0 0"/>'),
     "joint 'j1' <origin>", "rpy"),
    (LINKS + joint("j1", "a", "b", extra='<limit lower="1" upper="-1"/>'),
     "joint 'j1' <limit>", "above upper"),
    (LINKS + joint("j1", "a", "b", jtype="hinge"), "joint 'j1'", "type 'hinge'"),
    ('<link name="a"/><link name="b"/>' + joint("j1", "a", "b", extra='<mimic joint="x"/>'),
     "joint 'j1' <mimic>", "mimics 'x', which is not a joint"),
    (LINKS + joint("j1", "a", "b", extra='<mimic joint="j2"/>')
     + joint("j2", "b", "c", extra='<mimic joint="j1"/>'), "joint 'j1' <mimic>", "cycle"),
    (LINKS + joint("j1", "a", "b", extra='<mimic joint="j2"/>') + joint("j2", "b", "c", "fixed"),
     "joint 'j1' <mimic>", "fixed joint"),
    (LINKS + joint("j1", "a", "b"), "robot", "2 root links"),
    ('<link name="a"/><link name="a"/>', "link 'a'", "defined twice"),
    (LINKS + joint("j1", "a", "b") + joint("j1", "b", "c"), "joint 'j1'", "defined twice"),
    ('<link name="a"/>' + joint("j1", "a", "a"), "joint 'j1'", "same link"),
    ("", "robot", "no <link>"),
])
def test_broken_urdf_names_the_element(body, element, words):
    with pytest.raises(InvalidURDFError) as info:
        parse_urdf(robot(body))
    assert info.value.details["element"] == element
    assert words in info.value.message
    assert info.value.code == "invalid_urdf" and isinstance(info.value, InvalidInputError)


def test_a_cycle_is_named():
    body = ('<link name="root"/><link name="a"/><link name="b"/>' + joint("j1", "a", "b")
            + joint("j2", "b", "a"))
    with pytest.raises(InvalidURDFError, match="form a cycle") as info:
        parse_urdf(robot(body))
    assert set(info.value.details["joints"]) == {"j1", "j2"}


@pytest.mark.parametrize("text, words", [
    ("<robot name='r'><link name='a'/>", "not well-formed"),
    ("<model name='r'/>", "top element is <robot>"),
    ('<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:macro name="m"/>'
     '<link name="a"/></robot>', "xacro"),
    ("", "a URDF is XML"),
])
def test_not_a_urdf(text, words):
    with pytest.raises(InvalidURDFError, match=words):
        parse_urdf(text.encode() if text else 42)


# ----------------------------------------------------------------------------- hostile XML
BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [<!ENTITY lol "lol">
<!ENTITY lol1 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
<!ENTITY lol2 "&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;">
<!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
<!ENTITY lol9 "&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;">]>
<robot name="&lol9;"><link name="a"/></robot>"""


def test_billion_laughs_is_refused_unexpanded():
    with pytest.raises(InvalidURDFError, match="entity") as info:
        parse_urdf(BILLION_LAUGHS)
    assert info.value.details["element"] == "<!ENTITY>"
    assert "lol" * 10 not in info.value.message


def test_external_entities_are_refused(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("TOP-SECRET")
    for doc in (f'<!DOCTYPE r [<!ENTITY x SYSTEM "file://{secret}">]>'
                '<robot name="r"><link name="&x;"/></robot>',
                f'<!DOCTYPE r [<!ENTITY % p SYSTEM "file://{secret}"> %p;]>'
                '<robot name="r"><link name="a"/></robot>',
                f'<!DOCTYPE robot SYSTEM "file://{secret}"><robot name="r"><link name="a"/>'
                '</robot>'):
        try:
            d = parse_urdf(doc)
        except InvalidURDFError as exc:
            assert "TOP-SECRET" not in exc.message
        else:  # an external DTD that is never fetched: the URDF itself is fine
            assert d.links == ("a",) and "TOP-SECRET" not in repr(d)


def test_size_limits(tmp_path):
    big = robot('<link name="a"/>' + "<!--" + "x" * 2000 + "-->")
    with pytest.raises(InvalidURDFError, match="exceeds the limit of 1000 bytes"):
        parse_urdf(big, max_bytes=1000)
    f = tmp_path / "big.urdf"
    f.write_text(big)
    with pytest.raises(InvalidURDFError, match="more than the limit"):
        parse_urdf(f, max_bytes=1000)
    many = robot("".join(f'<link name="l{i}"/>' for i in range(50)))
    with pytest.raises(InvalidURDFError, match="more than the limit of 10"):
        parse_urdf(many, max_elements=10)
    assert MAX_URDF_BYTES >= 10 * 1024 * 1024


def test_a_file_path_reads_and_a_missing_one_is_named(tmp_path):
    f = tmp_path / "arm.urdf"
    f.write_text(SMALL_URDF)
    assert parse_urdf(f).name == parse_urdf(str(f)).name == "two_link"
    with pytest.raises(InvalidURDFError, match="cannot read URDF file .*missing.urdf"):
        parse_urdf(tmp_path / "missing.urdf")
