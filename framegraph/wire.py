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

from ._scalar import canonical, quat_from_rows, rpy_from_quat
from ._validation import as_scalar
from .errors import InvalidInputError, InvalidTransformError
from .rotations import euler_from_quat
from .transform import Transform, TransformKind

__all__ = ["transform_from_wire", "transform_to_wire", "lookup_to_wire", "edge_to_wire",
           "frame_to_wire", "tf_message_items", "transform_stamped", "ros_stamp"]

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
    if len(given) != 1:
        raise InvalidTransformError(
            "a transform needs exactly one of 'matrix', 'translation' + 'rotation', or "
            f"'intrinsics'; got {given or 'none of them'}", field="transform")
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
        if not isinstance(value, dict) or set(value) != {"x", "y", "z", "w"}:
            raise InvalidTransformError(
                "rotation.quaternion must be an object with exactly the fields x, y, z, w "
                "(named, so the order is never guessed)", field="rotation.quaternion")
        q = [value["x"], value["y"], value["z"], value["w"]]
        return Transform.from_quaternion(q, t, scale=scale, kind=kind)
    if form == "rpy":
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
    tests/test_wire_fast.py. A matrix that is not finite takes the batch path, which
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
            "kind": T.kind.value, "path": list(res.path), "time": res.time, **parts}


def edge_to_wire(e) -> dict[str, Any]:
    """An :class:`~framegraph.graph.EdgeInfo` as JSON."""
    return {"parent": e.parent, "child": e.child, "matrix": e.transform.matrix.tolist(),
            "kind": e.transform.kind.value, "static": e.static, "samples": e.samples,
            "first_stamp": e.first_stamp, "last_stamp": e.last_stamp, "ttl": e.ttl,
            "age": _finite_or_none(e.age), "stale": e.stale}


def frame_to_wire(f) -> dict[str, Any]:
    """A :class:`~framegraph.graph.FrameInfo` as JSON."""
    return {"name": f.name, "kind": str(f.kind), "parents": list(f.parents),
            "children": list(f.children), "description": f.description}


# ----------------------------------------------------------------------------- ROS
def ros_stamp(stamp: dict | None) -> float | None:
    """Seconds from a ROS 2 ``{sec, nanosec}`` or ROS 1 ``{secs, nsecs}`` stamp.

    A zero stamp (``0, 0``) means "no time" in ROS and gives None.
    """
    if stamp is None:
        return None
    # a parsed message may carry both spellings with the unused pair as None
    sec = next((stamp[k] for k in ("sec", "secs") if stamp.get(k) is not None), 0)
    nsec = next((stamp[k] for k in ("nanosec", "nsecs") if stamp.get(k) is not None), 0)
    if sec == 0 and nsec == 0:
        return None
    return as_scalar(sec, "header.stamp.sec") + as_scalar(nsec, "header.stamp.nanosec") * 1e-9


def tf_message_items(msg: dict, *, static: bool) -> list[tuple]:
    """``(parent, child, Transform, stamp)`` items of a tf2_msgs/TFMessage (rosbridge JSON).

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
        stamp = None if static else ros_stamp(header.get("stamp"))
        if not static and stamp is None:
            raise InvalidInputError(f"{where}.header.stamp is zero or missing; /tf samples "
                                    "need a time (use /tf_static for static transforms)",
                                    field=f"{where}.header.stamp")
        items.append((header.get("frame_id"), ts.get("child_frame_id"),
                      Transform.from_quaternion(q, translation), stamp))
    return items


def transform_stamped(res) -> dict[str, Any]:
    """A geometry_msgs/TransformStamped JSON for a rigid lookup result."""
    T = _finite_lookup(res)
    if T.kind is not TransformKind.RIGID:
        raise InvalidTransformError(
            f"the lookup {res.target} <- {res.source} is {T.kind.value}; a TransformStamped "
            "carries only rigid transforms (use /lookup)", field="kind")
    parts = rigid_parts(T)
    ns = round((res.time or 0.0) * 1e9)
    sec, nanosec = divmod(ns, 1_000_000_000)
    x, y, z = parts["translation"]
    return {"header": {"stamp": {"sec": int(sec), "nanosec": int(nanosec)},
                       "frame_id": res.target},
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
