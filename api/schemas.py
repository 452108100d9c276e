"""Request and response bodies (pydantic v2). Field names here are the HTTP contract."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Vec3 = list[float]
Rows = list[list[float]]


def _rows(low: int, high: int | None = None):
    """Rows of ``low`` (to ``high``) numbers each: the widths the geometry routes accept."""
    return list[Annotated[list[float], Field(min_length=low, max_length=high or low)]]

#: a frame name as :func:`framegraph.names.normalize_frame_name` accepts it (leading "/"
#: are stripped, then 1 to 128 letters, digits, "_ . - /")
FRAME_NAME_PATTERN = r"^/*[A-Za-z0-9_.\-][A-Za-z0-9_.\-/]{0,127}$"
FrameName = Annotated[str, Field(pattern=FRAME_NAME_PATTERN, max_length=256)]
#: the same rule for a query parameter: ``Query(..., **NAME_Q)``
NAME_Q = {"pattern": FRAME_NAME_PATTERN, "max_length": 256}
#: seconds a time-stamp may hold: an int64 of nanoseconds (+-9.22e9 s, year 2262)
STAMP_MAX = 9_223_372_036.0
Seconds = Annotated[float, Field(ge=-STAMP_MAX, le=STAMP_MAX, allow_inf_nan=False)]

_QUAT_90_Z = {"x": 0.0, "y": 0.0, "z": 0.7071067811865476, "w": 0.7071067811865476}


class _Body(BaseModel):
    # strict: "1" and true are no numbers (the schema says number, the service agrees)
    model_config = ConfigDict(extra="forbid", strict=True)


class QuaternionXYZW(_Body):
    """A quaternion by named fields (the order is never guessed)."""

    x: float
    y: float
    z: float
    w: float


class Euler(_Body):
    seq: str = Field(description="3 axes; lowercase extrinsic, uppercase intrinsic (scipy).",
                     examples=["ZYX"])
    angles: list[float] = Field(min_length=3, max_length=3)


class AxisAngle(_Body):
    axis: list[float] = Field(min_length=3, max_length=3)
    angle: float


class Rotation(_Body):
    """Exactly one rotation form."""

    quaternion: QuaternionXYZW | None = None
    rpy: list[float] | None = Field(None, min_length=3, max_length=3,
                                    description="[roll, pitch, yaw]: Rz(yaw) Ry(pitch) Rx(roll)")
    euler: Euler | None = None
    axis_angle: AxisAngle | None = None
    rotvec: list[float] | None = Field(None, min_length=3, max_length=3)
    matrix: list[list[float]] | None = Field(None, description="3x3 rotation matrix rows")

    @model_validator(mode="after")
    def _exactly_one(self):
        given = [k for k in type(self).model_fields if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("rotation needs exactly one of quaternion, rpy, euler, axis_angle, "
                             f"rotvec, matrix; got {given or 'none'}")
        return self


class Intrinsics(_Body):
    fx: float
    fy: float
    cx: float
    cy: float
    skew: float = 0.0


Kind = Literal["rigid", "similarity", "affine", "projective", "projection"]
Role = Literal["tree", "redundant"]


class StampIn(_Body):
    """An exact stamp: whole seconds and nanoseconds (ROS 2's builtin_interfaces/Time)."""

    sec: int = Field(ge=-9_223_372_036, le=9_223_372_035)
    nanosec: int = Field(0, ge=0, lt=1_000_000_000)


Stamp = Seconds | StampIn


class TransformIn(_Body):
    """One edge ``parent -> child`` holding ``T_parent_child``."""

    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra={"examples": [
        {"parent": "world", "child": "camera", "translation": [0.5, 0.0, 1.2],
         "rotation": {"quaternion": _QUAT_90_Z}},
        {"parent": "robot1/base_link", "child": "robot1/arm", "translation": [0, 0, 0.3],
         "rotation": {"rpy": [0, 0, 90]}, "degrees": True, "stamp": 12.5},
        {"parent": "image", "child": "camera",
         "intrinsics": {"fx": 500, "fy": 500, "cx": 320, "cy": 240}},
    ]})

    parent: FrameName = Field(
        description="Parent frame (the edge maps child coordinates into it).")
    child: FrameName = Field(description="Child frame.")
    matrix: Rows | None = Field(None, description="4x4 homogeneous matrix (3x4: projection).")
    translation: list[float] | None = Field(None, min_length=3, max_length=3)
    rotation: Rotation | None = None
    intrinsics: Intrinsics | None = None
    degrees: bool = False
    scale: float | None = Field(None, gt=0)
    kind: Kind | None = Field(None, description="Declared kind, verified against the matrix.")
    stamp: Stamp | None = Field(
        None, description="Seconds, or {sec, nanosec} (exact); makes the edge dynamic.")
    ttl: float | None = Field(None, gt=0, description="Time-to-live of a dynamic edge (s).")
    reparent: bool = Field(False, description=(
        "When the child has another tree parent, move it under this parent (removing the "
        "old tree edge) instead of answering 409 parent_conflict."))
    role: Role | None = Field(None, description=(
        "A new edge's role: 'tree' (default; lookups walk it) or 'redundant' (a second "
        "measurement: never changes a lookup, reported by /consistency). An existing edge "
        "keeps its role."))
    replace: bool = Field(False, description=(
        "Replace the edge whatever its kind (static/dynamic) or role, dropping its history, "
        "instead of answering 409 edge_kind_conflict."))


class TransformBatch(_Body):
    model_config = ConfigDict(extra="forbid", strict=True,
                              json_schema_extra={"examples": [{"transforms": [
        {"parent": "base", "child": "link1", "translation": [0, 0, 0.2],
         "rotation": {"rpy": [0, 0, 0.5]}, "stamp": 1.0},
        {"parent": "link1", "child": "link2", "translation": [0.3, 0, 0],
         "rotation": {"rpy": [0, 0.2, 0]}, "stamp": 1.0}]}]})

    # fail_fast: a body of 350,000 bad items would otherwise make 350,000 error objects
    # (~450 bytes of memory per byte of body) before max_batch is looked at
    transforms: list[TransformIn] = Field(fail_fast=True)


class FrameIn(_Body):
    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra={"examples": [
        {"kind": "spatial", "description": "the lab table"}]})

    kind: Literal["spatial", "image"] | None = Field(
        None, description="Omitted or null: the frame's kind if it exists, else spatial.")
    description: str | None = Field(
        None, max_length=1000,
        description="Omitted or null: keep the frame's description; \"\" clears it.")


class FrameOut(BaseModel):
    name: str
    kind: Literal["spatial", "image"]
    parent: str | None = Field(None, description="The tree parent (None for a root).")
    parents: list[str] = Field(description="Every frame with an edge into this one.")
    children: list[str] = Field(description="Every frame this one has an edge into.")
    description: str | None = None


class FramesOut(BaseModel):
    frames: list[FrameOut]
    next_cursor: str | None = Field(None, description="Only with limit or cursor: the cursor "
                                                      "of the next page, null after the last.")


class EdgeOut(BaseModel):
    parent: str
    child: str
    role: Role
    matrix: Rows | None = Field(description="Null for a dynamic edge whose history was cleared.")
    kind: Kind | None
    static: bool
    samples: int
    first_stamp: float | None
    last_stamp: float | None
    first_stamp_ns: int | None
    last_stamp_ns: int | None
    ttl: float | None
    age: float | None
    stale: bool


class EdgesOut(BaseModel):
    transforms: list[EdgeOut]
    next_cursor: str | None = Field(None, description="Only with limit or cursor: the cursor "
                                                      "of the next page, null after the last.")


class BatchOut(BaseModel):
    transforms: list[EdgeOut]
    created: list[bool]


class Health(BaseModel):
    status: Literal["ok", "degraded"]
    frames: int
    edges: int
    reason: str | None = Field(None, description="Why the service is degraded (a read-only "
                               "store; a replica resyncing or waiting for Redis).")


class LookupOut(BaseModel):
    target: str
    source: str
    matrix: Rows
    kind: Kind
    path: list[str]
    time: float | None = Field(description="Seconds; null when every edge is static.")
    time_ns: int | None = Field(description="The same time, exactly, in nanoseconds.")
    translation: list[float] | None = None
    quaternion: QuaternionXYZW | None = None
    rpy: list[float] | None = None


class PointsIn(_Body):
    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra={"examples": [
        {"target": "A", "source": "camera", "points": [[0.1, 0.2, 1.0], [0, 0, 2]]}]})

    target: FrameName
    source: FrameName
    points: _rows(3, 4) = Field(
        description="Rows of 3 (points) or 4 (homogeneous; h = 0: direction), all alike.")
    time: Stamp | None = Field(None, description="Seconds or {sec, nanosec}; omitted: latest.")
    path: list[FrameName] | None = Field(None, description=(
        "Walk exactly these frames, target (or image) first, over edges of any role."))


class VectorsIn(_Body):
    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra={"examples": [
        {"target": "A", "source": "camera", "vectors": [[0, 0, 1]]}]})

    target: FrameName
    source: FrameName
    vectors: _rows(3)
    time: Stamp | None = Field(None, description="Seconds or {sec, nanosec}; omitted: latest.")
    path: list[FrameName] | None = Field(None, description=(
        "Walk exactly these frames, target (or image) first, over edges of any role."))


class PlanesIn(_Body):
    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra={"examples": [
        {"target": "A", "source": "table", "planes": [[0, 0, 1, 0]]}]})

    target: FrameName
    source: FrameName
    planes: _rows(4) = Field(description="Rows [nx, ny, nz, d] with n . x + d = 0.")
    time: Stamp | None = Field(None, description="Seconds or {sec, nanosec}; omitted: latest.")
    path: list[FrameName] | None = Field(None, description=(
        "Walk exactly these frames, target (or image) first, over edges of any role."))


class PointsOut(BaseModel):
    points: Rows
    time: float | None
    time_ns: int | None = None


class VectorsOut(BaseModel):
    vectors: Rows
    time: float | None
    time_ns: int | None = None


class PlanesOut(BaseModel):
    planes: Rows
    time: float | None
    time_ns: int | None = None


class ProjectIn(_Body):
    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra={"examples": [
        {"image": "image", "source": "table", "points": [[0.1, 0.0, 0.0]]}]})

    image: FrameName
    source: FrameName
    points: _rows(3)
    time: Stamp | None = Field(None, description="Seconds or {sec, nanosec}; omitted: latest.")
    path: list[FrameName] | None = Field(None, description=(
        "Walk exactly these frames, target (or image) first, over edges of any role."))


class ProjectOut(BaseModel):
    pixels: list[list[float | None]] = Field(description="null where not in front.")
    depth: list[float]
    in_front: list[bool]
    time: float | None


class PlaneRef(_Body):
    frame: FrameName
    plane: list[float] = Field(min_length=4, max_length=4)


class BackprojectIn(_Body):
    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra={"examples": [
        {"image": "image", "target": "A", "pixels": [[320, 240]],
         "plane": {"frame": "table", "plane": [0, 0, 1, 0]}}]})

    image: FrameName
    target: FrameName
    pixels: _rows(2)
    plane: PlaneRef | None = None
    time: Stamp | None = Field(None, description="Seconds or {sec, nanosec}; omitted: latest.")
    path: list[FrameName] | None = Field(None, description=(
        "Walk exactly these frames, target (or image) first, over edges of any role."))


class BackprojectOut(BaseModel):
    origins: Rows | None = None
    directions: Rows | None = None
    points: list[list[float | None]] | None = None
    hit: list[bool] | None = None
    time: float | None = None


class LoopOut(BaseModel):
    parent: str = Field(description="The redundant edge's parent.")
    child: str = Field(description="The redundant edge's child.")
    role: Literal["redundant"] = "redundant"
    frames: list[str] = Field(description="The loop: child, up the tree to parent, back.")
    tree_path: list[str] | None = Field(description="The tree path from parent to child.")
    translation_error: float | None = Field(description="|t| of the residual (frame units).")
    rotation_error_deg: float | None = Field(description="Angle of the residual (degrees).")
    matrix_error: float | None
    time: float | None
    time_ns: int | None
    error: str | None


class ConsistencyOut(BaseModel):
    loops: list[LoopOut]
    next_cursor: str | None = Field(None, description="Only with limit or cursor: the cursor "
                                                      "of the next page, null after the last.")


# ---------------------------------------------------------------- ROS messages (rosbridge JSON)
_SEC_MAX = int(STAMP_MAX) - 1


Sec = Annotated[int, Field(ge=-_SEC_MAX, le=_SEC_MAX)]
Nanosec = Annotated[int, Field(ge=0, le=999_999_999)]


class RosTime(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    sec: Sec | None = None
    nanosec: Nanosec | None = None
    secs: Sec | None = None
    nsecs: Nanosec | None = None

    @model_validator(mode="before")
    @classmethod
    def _integral(cls, data):
        # JSON Schema's "integer" includes 12.0; strict mode still refuses "12" and true
        if isinstance(data, dict):
            return {k: int(v) if isinstance(v, float) and v.is_integer() else v
                    for k, v in data.items()}
        return data


class RosHeader(BaseModel):
    model_config = ConfigDict(extra="allow")
    stamp: RosTime | None = None
    frame_id: FrameName


class RosVector3(BaseModel):
    model_config = ConfigDict(strict=True)
    x: float
    y: float
    z: float


class RosTransform(BaseModel):
    translation: RosVector3
    rotation: QuaternionXYZW


class TransformStamped(BaseModel):
    model_config = ConfigDict(extra="allow")
    header: RosHeader
    child_frame_id: FrameName
    transform: RosTransform


class TFMessage(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{"transforms": [{
        "header": {"stamp": {"sec": 12, "nanosec": 500000000}, "frame_id": "odom"},
        "child_frame_id": "base_link",
        "transform": {"translation": {"x": 1.0, "y": 0.0, "z": 0.0},
                      "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}]}]})

    transforms: list[TransformStamped] = Field(fail_fast=True)  # (see TransformBatch)


class ErrorBody(BaseModel):
    model_config = ConfigDict(extra="allow")
    code: str
    message: str


class ErrorOut(BaseModel):
    error: ErrorBody
