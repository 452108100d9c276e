"""The lab demo: an arm with a camera on its tool, a table, a second camera on the table.

``framegraph serve --demo lab`` loads these frames into an empty graph and plays joint
motion back (:class:`JointPlayer`, 50 Hz of stamped samples) while it serves::

    world ─┬─ table ─┬─ marker                     (a fiducial on the table top)
           │         └─ table_camera ── (table_camera_image, intrinsics)
           └─ arm_mount ── arm_base ── link1 ~ link2 ~ link3 ── tool ── hand_camera
                                                       (hand_camera_image, intrinsics) ──┘
    arm_base ┄┄ table_camera   (redundant: an eye-to-hand calibration, closing a loop)

``~`` are the three joints (dynamic edges, stamped samples); ``┄`` is the redundant
calibration, 0.4 mm and 0.05 degrees off the tree's value so that ``framegraph check``
has a real residual to report. (The pedestal ``arm_mount`` keeps the redundant edge off
the shortest path from the table camera to the world on graphs without edge roles.)
Every number of the geometry is a module constant, so the examples and their tests can
recompute the answers independently.
"""

from __future__ import annotations

import inspect
import math
import threading
import time
from typing import Any

import numpy as np

from .transform import Transform

__all__ = ["TABLE", "ARM_MOUNT", "ARM_BASE", "LINK_OFFSETS", "JOINT_AXES", "TOOL", "HAND_EYE",
           "TABLE_CAMERA", "MARKER", "HAND_INTRINSICS", "TABLE_INTRINSICS",
           "CALIBRATION_ERROR", "JOINT_EDGES", "joint_angles", "joint_items", "lab_edges",
           "redundant_calibration", "load_lab", "JointPlayer"]

# (translation, rpy in degrees) of each static edge parent -> child
TABLE = ([0.8, 0.0, 0.75], [0.0, 0.0, 0.0])          # world -> table (its top surface)
ARM_MOUNT = ([0.2, 0.0, 0.0], [0.0, 0.0, 0.0])       # world -> arm_mount (pedestal's foot)
ARM_BASE = ([0.0, 0.0, 0.75], [0.0, 0.0, 0.0])       # arm_mount -> arm_base (its top)
TOOL = ([0.30, 0.0, 0.0], [0.0, 0.0, 0.0])           # link3 -> tool
HAND_EYE = ([0.05, 0.0, 0.02], [0.0, 90.0, 0.0])     # tool -> hand_camera (looks along tool x)
TABLE_CAMERA = ([0.0, -0.6, 0.6], [-135.0, 0.0, 0.0])  # table -> table_camera (looks at origin)
MARKER = ([0.10, 0.05, 0.0], [0.0, 0.0, 30.0])        # table -> marker
HAND_INTRINSICS = (600.0, 600.0, 320.0, 240.0)       # fx, fy, cx, cy
TABLE_INTRINSICS = (800.0, 800.0, 320.0, 240.0)
# the eye-to-hand calibration's error: (translation in m, rotation in degrees about z)
CALIBRATION_ERROR = ([0.0004, 0.0, 0.0], 0.05)

# joint edges parent -> child: T = translation(offset) rotation(axis, q)
JOINT_EDGES = (("arm_base", "link1"), ("link1", "link2"), ("link2", "link3"))
LINK_OFFSETS = ([0.0, 0.0, 0.30], [0.0, 0.0, 0.05], [0.40, 0.0, 0.0])
JOINT_AXES = ([0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0])


def _static(translation, rpy_deg) -> Transform:
    return Transform.from_rpy(rpy_deg, translation, degrees=True)


def joint_angles(t: float) -> np.ndarray:
    """The played-back joint angles (radians) at ``t`` seconds: slow sines, never singular.

    Examples
    --------
    >>> joint_angles(0.0).round(3).tolist()
    [0.0, 0.5, -0.9]
    """
    return np.array([0.5 * math.sin(2 * math.pi * 0.05 * t),
                     0.5 + 0.25 * math.sin(2 * math.pi * 0.10 * t),
                     -0.9 + 0.3 * math.sin(2 * math.pi * 0.07 * t)])


def joint_items(q, stamp: float | None, ttl: float | None = None) -> list[dict]:
    """The three joint edges for angles ``q`` as :meth:`FrameGraph.set_transforms` items.

    Examples
    --------
    >>> [i["child"] for i in joint_items([0, 0, 0], 1.0)]
    ['link1', 'link2', 'link3']
    """
    out = []
    for (parent, child), offset, axis, angle in zip(JOINT_EDGES, LINK_OFFSETS, JOINT_AXES, q,
                                                    strict=True):
        T = Transform.from_axis_angle(axis, float(angle), offset)
        item: dict[str, Any] = {"parent": parent, "child": child, "transform": T, "stamp": stamp}
        if ttl is not None:
            item["ttl"] = ttl
        out.append(item)
    return out


def lab_edges() -> list[tuple[str, str, Transform]]:
    """``(parent, child, T_parent_child)`` of the lab's static tree edges."""
    return [
        ("world", "table", _static(*TABLE)),
        ("world", "arm_mount", _static(*ARM_MOUNT)),
        ("arm_mount", "arm_base", _static(*ARM_BASE)),
        ("link3", "tool", _static(*TOOL)),
        ("tool", "hand_camera", _static(*HAND_EYE)),
        ("hand_camera_image", "hand_camera", Transform.from_intrinsics(*HAND_INTRINSICS)),
        ("table", "table_camera", _static(*TABLE_CAMERA)),
        ("table_camera_image", "table_camera", Transform.from_intrinsics(*TABLE_INTRINSICS)),
        ("table", "marker", _static(*MARKER)),
    ]


def redundant_calibration() -> Transform:
    """``T_arm_base_table_camera`` as an eye-to-hand calibration measured it (slightly off)."""
    T_world_base = _static(*ARM_MOUNT) @ _static(*ARM_BASE)
    exact = T_world_base.inverse() @ _static(*TABLE) @ _static(*TABLE_CAMERA)
    dt, angle = CALIBRATION_ERROR
    error = Transform.from_axis_angle([0, 0, 1], angle, dt, degrees=True)
    return exact @ error


def _set_redundant(graph, parent: str, child: str, T: Transform) -> None:
    # role="redundant" where the graph knows edge roles; a plain second parent before that
    if "role" in inspect.signature(type(graph).set_transform).parameters:
        graph.set_transform(parent, child, T, role="redundant")
    else:
        graph.set_transform(parent, child, T)


def load_lab(graph, *, now: float | None = None, ttl: float | None = None):
    """Add the lab frames to ``graph``: static edges in one batch, the redundant calibration,
    and one joint sample at ``now`` (default: the wall clock); return ``graph``.

    Examples
    --------
    >>> from framegraph import FrameGraph
    >>> g = load_lab(FrameGraph(), now=0.0)
    >>> g.lookup("world", "tool", 0.0).path[0]
    'world'
    """
    graph.set_transforms(lab_edges())
    _set_redundant(graph, "arm_base", "table_camera", redundant_calibration())
    stamp = time.time() if now is None else now
    graph.set_transforms(joint_items(joint_angles(stamp), stamp, ttl))
    return graph


class JointPlayer:
    """Publish :func:`joint_angles` of the wall clock to ``graph`` at ``rate`` Hz in a thread.

    Each tick is one ``set_transforms`` batch of the three joints, stamped with the wall
    clock (and handed to ``on_publish``, e.g. the service's delay metrics); ``ttl``
    (default 1 s) makes the joints stale soon after the player stops. A failed tick (e.g.
    a joint edge removed by a client) is skipped; the player keeps going.

    Examples
    --------
    >>> from framegraph import FrameGraph
    >>> g = load_lab(FrameGraph())
    >>> with JointPlayer(g, rate=100.0) as p:
    ...     time.sleep(0.05)
    >>> p.ticks > 0
    True
    """

    def __init__(self, graph, rate: float = 50.0, ttl: float | None = 1.0, on_publish=None):
        if not rate > 0:
            raise ValueError(f"rate must be > 0 Hz; got {rate}")
        self.graph, self.rate, self.ttl = graph, rate, ttl
        self.on_publish = on_publish  # called with each tick's items after they are applied
        self.ticks = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> JointPlayer:
        self._thread = threading.Thread(target=self._run, name="framegraph-lab-joints",
                                        daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        period = 1.0 / self.rate
        next_tick = time.monotonic()
        while not self._stop.is_set():
            now = time.time()
            try:
                items = joint_items(joint_angles(now), now, self.ttl)
                self.graph.set_transforms(items)
                self.ticks += 1
                if self.on_publish is not None:
                    self.on_publish(items)
            except Exception:  # noqa: BLE001 - a refused tick is skipped, the next one tried
                pass
            next_tick += period
            self._stop.wait(max(0.0, next_tick - time.monotonic()))

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def __enter__(self) -> JointPlayer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
