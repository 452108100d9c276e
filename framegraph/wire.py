"""The JSON wire forms of transforms, edges and lookups (shared by the API, client and CLI).

A transform travels either as ``{"matrix": rows}`` (4x4, or 3x4 for a projection) or
as ``{"translation": [x, y, z], "rotation": {...}}`` where the rotation is exactly one of::

    {"quaternion": {"x": .., "y": .., "z": .., "w": ..}}   named fields: never a bare list
    {"rpy": [roll, pitch, yaw]}                            Rz(yaw) Ry(pitch) Rx(roll)
    {"euler": {"seq": "ZYX", "angles": [a, b, c]}}         lowercase extrinsic, uppercase intrinsic
    {"axis_angle": {"axis": [x, y, z], "angle": a}}
    {"rotvec": [x, y, z]}
    {"matrix": 3x3 rows}

with optional ``"degrees"``, ``"scale"`` and ``"kind"`` (declared, verified). A
projection may be given as ``{"intrinsics": {"fx", "fy", "cx", "cy", "skew"}}``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._scalar import canonical, qts_to_flat12, quat_from_rows, quat_from_rpy, rpy_from_quat
from .errors import InvalidInputError, InvalidTransformError
from .rotations import euler_from_quat
from .stamps import ros_time, to_ns
from .transform import QUATERNION_UNIT_ATOL, Transform, TransformKind

__all__ = ["transform_from_wire", "transform_to_wire", "lookup_to_wire", "edge_to_wire",
           "frame_to_wire", "tf_message_items", "transform_stamped", "ros_stamp",
           "change_to_wire", "change_from_wire"]

_TRANSFORM_KEYS = {"matrix", "translation", "rotation", "intrinsics", "degrees", "scale", "kind"}
_ROTATION_FORMS = ("quaternion", "rpy", "euler", "axis_angle", "rotvec", "matrix")


def _get(d: dict, key: str, where: str):
    if key not in d or d[key] is None:
        raise InvalidTransformError(f"{where} needs field {key!r}", field=f"{where}.{key}")
    return d[key]


def transform_from_wire(body: dict[str, Any]) -> Transform:
    """Build a :class:`Transform` from its JSON wire form (see the module docstring).

    Examples
    --------
    >>> T = transform_from_wire({"translation": [1, 2, 3],
    ...                          "rotation": {"quaternion": {"x": 0, "y": 0, "z": 0, "w": 1}}})
    >>> T.translation
    array([1., 2., 3.])

    Every problem with the body (a NaN, a quaternion off unit norm, a reflection given
    as a rotation matrix, a bad shape) is an :class:`InvalidTransformError`.
    """
    try:
        return _transform_from_wire(body)
    except InvalidTransformError:
        raise
    except InvalidInputError as exc:
        raise InvalidTransformError(exc.message, **exc.details) from None


def _transform_from_wire(body: dict[str, Any]) -> Transform:
    unknown = set(body) - _TRANSFORM_KEYS
    if unknown:
        raise InvalidTransformError(
            f"unknown transform field(s) {', '.join(sorted(map(str, unknown)))}; a transform "
            f"has {', '.join(sorted(_TRANSFORM_KEYS))}", field=sorted(map(str, unknown))[0])
    degrees = bool(body.get("degrees") or False)
    scale = body.get("scale")
    scale = 1.0 if scale is None else scale
    kind = body.get("kind")
    given = [k for k in ("matrix", "rotation", "intrinsics") if body.get(k) is not None]
    if not given and body.get("translation") is not None:
        # a translation alone: the identity rotation (the most common calibration edge)
        return Transform.from_quaternion([0.0, 0.0, 0.0, 1.0], body["translation"],
                                         scale=scale, kind=kind)
    if len(given) != 1:
        found = sorted(k for k, v in body.items() if v is not None)
        raise InvalidTransformError(
            "a transform needs one of 'matrix', 'translation' and/or 'rotation', or "
            f"'intrinsics'; got {' and '.join(map(repr, given)) if given else 'none of them'}"
            f" (fields found: {', '.join(found) or 'none'})", field="transform")
    if "matrix" in given:
        if body.get("translation") is not None:
            raise InvalidTransformError("give either 'matrix' or 'translation' + 'rotation', "
                                        "not both", field="translation")
        T = Transform(body["matrix"], kind)
        if scale != 1.0:
            raise InvalidTransformError("'scale' applies to 'translation' + 'rotation' only; "
                                        "put the scale in the matrix", field="scale")
        return T
    if "intrinsics" in given:
        k = body["intrinsics"]
        if not isinstance(k, dict):
            raise InvalidTransformError("intrinsics must be an object {fx, fy, cx, cy, skew}",
                                        field="intrinsics")
        T = Transform.from_intrinsics(_get(k, "fx", "intrinsics"), _get(k, "fy", "intrinsics"),
                                      _get(k, "cx", "intrinsics"), _get(k, "cy", "intrinsics"),
                                      k.get("skew") or 0.0)
        if kind not in (None, "projection", TransformKind.PROJECTION):
            raise InvalidTransformError(f"intrinsics make a projection, not {kind}",
                                        field="kind")
        return T
    rot = body["rotation"]
    t = body.get("translation")
    if not isinstance(rot, dict) or len([f for f in _ROTATION_FORMS if f in rot]) != 1 \
            or set(rot) - set(_ROTATION_FORMS):
        raise InvalidTransformError(
            "rotation must be an object with exactly one of "
            f"{', '.join(_ROTATION_FORMS)}; got {sorted(rot) if isinstance(rot, dict) else rot}",
            field="rotation")
    form, value = next(iter(rot.items()))
    if form == "quaternion":
        if scale == 1.0 and kind in (None, "rigid", TransformKind.RIGID):
            fast = _rigid_from_quaternion_floats(value, t)
            if fast is not None:
                return fast
        if not isinstance(value, dict) or set(value) != {"x", "y", "z", "w"}:
            raise InvalidTransformError(
                "rotation.quaternion must be an object with exactly the fields x, y, z, w "
                "(named, so the order is never guessed)", field="rotation.quaternion")
        q = [value["x"], value["y"], value["z"], value["w"]]
        return Transform.from_quaternion(q, t, scale=scale, kind=kind)
    if form == "rpy":
        if scale == 1.0 and kind in (None, "rigid", TransformKind.RIGID):
            fast = _rigid_from_rpy_floats(value, t, degrees)
            if fast is not None:
                return fast
        return Transform.from_rpy(value, t, degrees=degrees, scale=scale, kind=kind)
    if form == "euler":
        if not isinstance(value, dict):
            raise InvalidTransformError("rotation.euler must be {seq, angles}",
                                        field="rotation.euler")
        return Transform.from_euler(_get(value, "seq", "rotation.euler"),
                                    _get(value, "angles", "rotation.euler"), t,
                                    degrees=degrees, scale=scale, kind=kind)
    if form == "axis_angle":
        if not isinstance(value, dict):
            raise InvalidTransformError("rotation.axis_angle must be {axis, angle}",
                                        field="rotation.axis_angle")
        return Transform.from_axis_angle(_get(value, "axis", "rotation.axis_angle"),
                                         _get(value, "angle", "rotation.axis_angle"), t,
                                         degrees=degrees, scale=scale, kind=kind)
    if form == "rotvec":
        return Transform.from_rotvec(value, t, degrees=degrees, scale=scale, kind=kind)
    return Transform.from_rotation_matrix(value, t, scale=scale, kind=kind)


def _is_num(v) -> bool:
    try:
        return (type(v) is float or type(v) is int) and math.isfinite(v)
    except OverflowError:  # an int beyond float range: the general path names it
        return False


def _rigid_from_quaternion_floats(q, t) -> Transform | None:
    """``Transform.from_quaternion(q, t)`` of a wire body in float math (~10 us, not ~150).

    The stream's hot path: a 6-joint arm at 1 kHz is 6,000 of these a second. Only for
    the plain case (named fields, finite numbers, unit norm within
    ``QUATERNION_UNIT_ATOL``, a translation of three numbers or none); anything else
    returns None and takes the general path, which raises the errors it always raised.
    The quaternion is normalised as ``from_quaternion`` does; the matrix is the one scalar
    formula (:func:`framegraph._scalar.qts_to_flat12`), so the two agree to rounding
    (tests/test_stream_wire.py).
    """
    if not isinstance(q, dict) or len(q) != 4:
        return None
    try:
        x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    except KeyError:
        return None
    if t is None:
        t = (0.0, 0.0, 0.0)
    elif not isinstance(t, (list, tuple)) or len(t) != 3:
        return None
    if not all(map(_is_num, (x, y, z, w, *t))):
        return None
    return _rigid_from_unit_floats(x, y, z, w, float(t[0]), float(t[1]), float(t[2]))


def _rigid_from_rpy_floats(rpy, t, degrees: bool) -> Transform | None:
    """``Transform.from_rpy(rpy, t, degrees=degrees)`` of a wire body in float math, by
    the quaternion of the angles (:func:`framegraph._scalar.quat_from_rpy`): the same
    rotation, to rounding (tests/test_stream_wire.py), at a tenth of the cost of the
    general path's small-array kernels. Only for three finite numbers and a translation
    of three or none; anything else returns None and takes the general path (and its
    errors)."""
    if not isinstance(rpy, (list, tuple)) or len(rpy) != 3:
        return None
    if t is None:
        t = (0.0, 0.0, 0.0)
    elif not isinstance(t, (list, tuple)) or len(t) != 3:
        return None
    if not all(map(_is_num, (*rpy, *t))):
        return None
    r, p, y = (math.radians(a) for a in rpy) if degrees else map(float, rpy)
    if not all(map(math.isfinite, (r, p, y))):
        return None
    return _rigid_from_unit_floats(*quat_from_rpy(r, p, y), float(t[0]), float(t[1]),
                                   float(t[2]))


_LAST_ROW = (0.0, 0.0, 0.0, 1.0)


def _rigid_from_unit_floats(x, y, z, w, tx: float, ty: float, tz: float) -> Transform | None:
    """:func:`_rigid_from_quaternion_floats` of numbers already checked finite (the
    stream's body parser checks them itself): None when the quaternion is off unit norm
    by more than ``QUATERNION_UNIT_ATOL``."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not abs(n - 1.0) <= QUATERNION_UNIT_ATOL:
        return None
    m = np.array(qts_to_flat12(x / n, y / n, z / n, w / n, tx, ty, tz, 1.0)
                 + _LAST_ROW).reshape(4, 4)
    return Transform._trusted(m, TransformKind.RIGID)


def transform_to_wire(T: Transform) -> dict[str, Any]:
    """``{"matrix": rows, "kind": str}``: exact, for any kind."""
    return {"matrix": T.matrix.tolist(), "kind": T.kind.value}


def _finite_or_none(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def rigid_parts(T: Transform) -> dict[str, Any]:
    """``translation``, ``quaternion`` (w >= 0) and ``rpy`` (radians) of a rigid transform."""
    if T.kind is not TransformKind.RIGID:
        return {"translation": None, "quaternion": None, "rpy": None}
    return _rigid_parts_of_rows(T.matrix.tolist(), T)


def _rigid_parts_of_rows(rows: list, T: Transform) -> dict[str, Any]:
    """:func:`rigid_parts` of a rigid ``T`` given its matrix as nested lists, in float math.

    The same steps as ``T.as_quaternion()`` (Shepperd, then the sign rule of the batch
    ``canonical``) and ``euler_from_quat("xyz", q, warn=False)``, in their scalar forms
    (:mod:`framegraph._scalar`): the batch kernels cost ~60 us on one matrix, this
    ~5 us. The answers agree bit for bit in every case tried, and within 1e-12 by
    tests/test_wire.py. A matrix that is not finite takes the batch path, which
    raises the errors it always raised.
    """
    (r00, r01, r02, t0), (r10, r11, r12, t1), (r20, r21, r22, t2) = rows[:3]
    # a rigid transform has scale 1, so T.rotation is the top-left block as is
    x, y, z, w = quat_from_rows(((r00, r01, r02), (r10, r11, r12), (r20, r21, r22)))
    if not math.isfinite(x + y + z + w):
        return _rigid_parts_numpy(T)
    x, y, z, w = canonical(x, y, z, w)
    return {"translation": [t0, t1, t2],
            "quaternion": {"x": x, "y": y, "z": z, "w": w},
            "rpy": rpy_from_quat(x, y, z, w)}


def _rigid_parts_numpy(T: Transform) -> dict[str, Any]:
    """:func:`rigid_parts` through the batch kernels (the reference of the float path)."""
    q = T.as_quaternion()
    rpy = euler_from_quat("xyz", q, warn=False)  # the same quaternion: converted once
    return {"translation": T.translation.tolist(),
            "quaternion": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]),
                           "w": float(q[3])},
            "rpy": rpy.tolist()}


def _finite_lookup(res) -> Transform:
    """The transform of a lookup result; an error if composing it overflowed float64."""
    T = res.transform
    if not np.isfinite(T.matrix).all():
        raise InvalidTransformError(
            f"the lookup {res.target} <- {res.source} along {' -> '.join(res.path)} is not "
            "finite: composing its edges overflows float64 (some edge values are too large)",
            field="matrix", target=res.target, source=res.source, path=list(res.path))
    return T


def lookup_to_wire(res) -> dict[str, Any]:
    """The ``GET /lookup`` answer for a :class:`~framegraph.graph.LookupResult`."""
    T = _finite_lookup(res)
    rows = T.matrix.tolist()
    parts = (_rigid_parts_of_rows(rows, T) if T.kind is TransformKind.RIGID
             else {"translation": None, "quaternion": None, "rpy": None})
    return {"target": res.target, "source": res.source, "matrix": rows,
            "kind": T.kind.value, "path": list(res.path), "time": res.time,
            "time_ns": res.time_ns, **parts}


def edge_to_wire(e) -> dict[str, Any]:
    """An :class:`~framegraph.records.EdgeInfo` as JSON."""
    T = e.transform
    return {"parent": e.parent, "child": e.child, "role": e.role.value,
            "matrix": None if T is None else T.matrix.tolist(),
            "kind": None if T is None else T.kind.value, "static": e.static,
            "samples": e.samples, "first_stamp": e.first_stamp, "last_stamp": e.last_stamp,
            "first_stamp_ns": e.first_stamp_ns, "last_stamp_ns": e.last_stamp_ns,
            "ttl": e.ttl, "age": _finite_or_none(e.age), "stale": e.stale}


def frame_to_wire(f) -> dict[str, Any]:
    """A :class:`~framegraph.records.FrameInfo` as JSON."""
    return {"name": f.name, "kind": str(f.kind), "parent": f.parent,
            "parents": list(f.parents), "children": list(f.children),
            "description": f.description}


# ----------------------------------------------------------------------------- ROS
def ros_stamp(stamp: dict | None, field: str = "header.stamp") -> int | None:
    """Integer nanoseconds from a ROS 2 ``{sec, nanosec}`` or ROS 1 ``{secs, nsecs}``
    stamp, exactly. A zero stamp (``0, 0``) means "no time" in ROS and gives None.
    """
    if stamp is None:
        return None
    # a parsed message may carry both spellings with the unused pair as None
    sec = next((stamp[k] for k in ("sec", "secs") if stamp.get(k) is not None), 0)
    nsec = next((stamp[k] for k in ("nanosec", "nsecs") if stamp.get(k) is not None), 0)
    ns = to_ns({"sec": sec, "nanosec": nsec}, field)
    return None if ns == 0 else ns


def tf_message_items(msg: dict, *, static: bool) -> list[dict]:
    """``set_transforms`` items of a tf2_msgs/TFMessage (rosbridge JSON), stamps exact.

    ``static=True`` (``/tf_static``) ignores stamps; otherwise a message with a zero stamp
    is an error, since a dynamic sample needs a time.
    """
    items = []
    for i, ts in enumerate(msg.get("transforms") or []):
        where = f"transforms[{i}]"
        header = ts.get("header") or {}
        tr = ts.get("transform") or {}
        t = tr.get("translation") or {}
        r = tr.get("rotation") or {}
        try:
            translation = [t["x"], t["y"], t["z"]]
            q = [r["x"], r["y"], r["z"], r["w"]]
        except KeyError as exc:
            raise InvalidInputError(f"{where}.transform is missing {exc.args[0]!r}",
                                    field=f"{where}.transform") from None
        stamp = None if static else ros_stamp(header.get("stamp"), f"{where}.header.stamp")
        if not static and stamp is None:
            raise InvalidInputError(f"{where}.header.stamp is zero or missing; /tf samples "
                                    "need a time (use /tf_static for static transforms)",
                                    field=f"{where}.header.stamp")
        items.append({"parent": header.get("frame_id"), "child": ts.get("child_frame_id"),
                      "transform": Transform.from_quaternion(q, translation),
                      "stamp_ns": stamp})
    return items


def transform_stamped(res) -> dict[str, Any]:
    """A geometry_msgs/TransformStamped JSON for a rigid lookup result."""
    T = _finite_lookup(res)
    if T.kind is not TransformKind.RIGID:
        raise InvalidTransformError(
            f"the lookup {res.target} <- {res.source} is {T.kind.value}; a TransformStamped "
            "carries only rigid transforms (use /lookup)", field="kind")
    parts = rigid_parts(T)
    x, y, z = parts["translation"]
    return {"header": {"stamp": ros_time(res.time_ns or 0), "frame_id": res.target},
            "child_frame_id": res.source,
            "transform": {"translation": {"x": x, "y": y, "z": z},
                          "rotation": parts["quaternion"]}}


def as_points_array(value, name: str = "points", widths=(3, 4)) -> np.ndarray:
    """A float array ``(N, w)`` from JSON rows, with errors that name the field."""
    from ._validation import as_batch

    try:
        empty = np.size(value) == 0
    except (TypeError, ValueError):  # ragged rows: as_batch names the field and the problem
        empty = False
    arr, _ = as_batch(np.zeros((0, widths[0])) if empty else value, name, widths)
    return arr


# ----------------------------------------------------------------------------- change records
def change_to_wire(change) -> dict[str, Any]:
    """A change record (:mod:`framegraph.changes`) as JSON: ``{"type": class name, ...}``.

    Generic over the dataclass fields, so fields added to a record travel unchanged;
    arrays become nested lists.

    Examples
    --------
    >>> from framegraph.changes import RemoveEdge
    >>> change_to_wire(RemoveEdge("world", "robot"))
    {'type': 'RemoveEdge', 'parent': 'world', 'child': 'robot'}
    """
    import dataclasses
    import enum

    out: dict[str, Any] = {"type": type(change).__name__}
    for f in dataclasses.fields(change):
        value = getattr(change, f.name)
        if isinstance(value, np.ndarray):
            value = value.tolist()
        elif isinstance(value, np.generic):
            value = value.item()
        elif isinstance(value, enum.Enum):
            value = value.value
        elif isinstance(value, float) and not math.isfinite(value):
            value = None
        out[f.name] = value
    return out


def change_from_wire(data: dict[str, Any]):
    """The change record of :func:`change_to_wire`'s JSON (unknown fields are ignored).

    Examples
    --------
    >>> change_from_wire({"type": "RemoveEdge", "parent": "world", "child": "robot"})
    RemoveEdge(parent='world', child='robot')
    """
    import dataclasses

    from . import changes

    name = data.get("type") if isinstance(data, dict) else None
    cls = getattr(changes, name, None) if name in changes.__all__ else None
    if cls is None or not dataclasses.is_dataclass(cls):
        raise InvalidInputError(f"unknown change record type {name!r}", field="type")
    known = {f.name for f in dataclasses.fields(cls)}
    kwargs = {k: v for k, v in data.items() if k in known}
    if isinstance(kwargs.get("matrix"), list):
        m = np.array(kwargs["matrix"], dtype=np.float64)
        m.flags.writeable = False
        kwargs["matrix"] = m
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise InvalidInputError(f"change record {name}: {exc}", field="type") from None
