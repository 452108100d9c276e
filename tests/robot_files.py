"""Real robot descriptions for the tests: the URDFs that ``example-robot-data`` ships.

``example-robot-data`` (a test-only dependency, from PyPI) installs its robots under
``cmeel.prefix/share/example-robot-data/robots/`` of the environment; their meshes are
``package://`` references, which framegraph never opens.
"""

from __future__ import annotations

import functools
import importlib.metadata
from pathlib import Path

__all__ = ["urdf_path", "ARMS", "SMALL_URDF"]

# arms with 6-7 joints (and grippers: a mimic joint, prismatic fingers), then larger robots
ARMS = ["ur5_robot.urdf", "ur10_robot.urdf", "panda.urdf", "xarm7.urdf", "kinova.urdf",
        "z1.urdf", "talos_left_arm.urdf"]

SMALL_URDF = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="upper"><visual><geometry><mesh filename="package://nowhere/upper.stl"/>
  </geometry></visual></link>
  <link name="tool"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="10" velocity="1"/>
  </joint>
  <joint name="wrist" type="fixed">
    <parent link="upper"/><child link="tool"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
  </joint>
</robot>
"""


@functools.cache
def _files() -> dict[str, Path]:
    dist = importlib.metadata.distribution("example-robot-data")
    out = {}
    for f in dist.files or ():
        if str(f).endswith(".urdf"):
            out.setdefault(Path(str(f)).name, Path(dist.locate_file(f)))
    return out


def urdf_path(name: str) -> Path:
    """The installed file of ``example-robot-data``'s URDF ``name`` (e.g. ``panda.urdf``)."""
    return _files()[name]
