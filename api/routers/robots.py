"""Robots from URDF (``/robots``) and ``sensor_msgs/JointState`` in (``/joint_states``)."""

from __future__ import annotations

import json
import re
import time

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict, Field
from starlette.concurrency import run_in_threadpool

from framegraph import robots as lib
from framegraph._robot_wire import joint_state_positions, robot_to_wire
from framegraph.errors import InvalidInputError
from framegraph.transform import Transform
from framegraph.urdf import origin_matrix
from framegraph.wire import transform_from_wire

from ..deps import Graph, require_read, require_write
from ..jsonbody import model_body, request_body, values_check
from ..schemas import NAME_Q, STAMP_MAX, RosTime
from ._common import ERRORS, json_response

router = APIRouter(tags=["robots"], responses=ERRORS)


class RobotIn(BaseModel):
    """The JSON form of ``POST /robots``; the XML form takes these as query parameters."""

    model_config = ConfigDict(extra="forbid")
    urdf: str = Field(min_length=1, description="The URDF XML text.")
    name: str | None = None
    prefix: str = ""
    parent: str | None = None
    transform: dict | None = None
    initial: dict[str, float] | None = None


class LimitsOut(BaseModel):
    lower: float | None
    upper: float | None
    effort: float | None
    velocity: float | None


class MimicOut(BaseModel):
    joint: str
    multiplier: float
    offset: float


class JointOut(BaseModel):
    name: str
    urdf_name: str
    type: str
    parent: str
    child: str
    axis: list[float] | None
    limits: LimitsOut | None
    mimic: MimicOut | None
    position: float | None
    stamp: float | None


class RobotOut(BaseModel):
    name: str
    urdf_name: str
    prefix: str
    root: str
    parent: str | None
    links: list[str]
    joints: list[JointOut]


class RobotsOut(BaseModel):
    robots: list[RobotOut]


#: a robot's name (framegraph.robots): letters, digits and _ . -, parts apart by single "/"
ROBOT_NAME_Q = {"pattern": r"^[A-Za-z0-9_.\-]+(?:/[A-Za-z0-9_.\-]+)*$", "max_length": 128}
#: a prefix of frame and joint names ("left/"): what a frame name may hold, or nothing
PREFIX_PATTERN = r"^[A-Za-z0-9_.\-/]*$"
MAX_STATE = 10_000  # joints in one JointState: far above any robot, and a bound on memory


class JointStateHeader(BaseModel):
    model_config = ConfigDict(extra="allow")
    stamp: RosTime | None = None
    frame_id: str | None = None


class JointState(BaseModel):
    """``sensor_msgs/JointState`` (rosbridge JSON); ``velocity`` and ``effort`` are ignored."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [{
        "header": {"stamp": {"sec": 12, "nanosec": 500000000}},
        "name": ["shoulder_pan_joint", "elbow_joint"], "position": [0.5, -1.2]}]})
    header: JointStateHeader | None = None
    name: list[str] = Field(json_schema_extra={"uniqueItems": True}, max_length=MAX_STATE,
                            fail_fast=True, description="Joint names, each once.")
    position: list[float] = Field(max_length=MAX_STATE, fail_fast=True,
                                  description="One position per name, in name's order "
                                              "(radians or metres).")
    velocity: list[float] | None = Field(None, max_length=MAX_STATE, fail_fast=True)
    effort: list[float] | None = Field(None, max_length=MAX_STATE, fail_fast=True)


class JointStatesOut(BaseModel):
    applied: int
    stamp: float
    robots: list[str]


_POST_BODY = {"requestBody": {"required": True, "content": {
    "application/xml": {"schema": {"type": "string", "minLength": 1},
                        "example": '<robot name="arm"><link name="base"/></robot>'},
    "application/json": {"schema": RobotIn.model_json_schema()}}}}


# a number of at most 30 + 30 digits and a 2-digit exponent (so always finite), and three
# of them apart by commas or spaces: the published pattern of the xyz and rpy queries
_NUMBER = r"[+-]?(?:[0-9]{1,30}(?:\.[0-9]{0,30})?|\.[0-9]{1,30})(?:[eE][+-]?[0-9]{1,2})?"
_SEP = r"(?:[ ]*,[ ]*|[ ]+)"
_TRIPLE = rf"[ ]*{_NUMBER}{_SEP}{_NUMBER}{_SEP}{_NUMBER}[ ]*"
TRIPLE_PATTERN = rf"^{_TRIPLE}$"


def _triple_query(what: str):
    # the pattern is published (json_schema_extra) and checked in _query_transform, which
    # says what is wrong in the service's words rather than pydantic's "should match"
    return Query(None, max_length=200, json_schema_extra={"pattern": TRIPLE_PATTERN},
                 description=f"{what}: 3 numbers apart by commas or spaces (e.g. 0,0,0.5).")


def _query_transform(xyz: str | None, rpy: str | None) -> Transform | None:
    if xyz is None and rpy is None:
        return None
    parts = []
    for field, text in (("xyz", xyz), ("rpy", rpy)):
        if text is None:
            parts.append([0.0, 0.0, 0.0])
            continue
        if not re.fullmatch(_TRIPLE, text):
            raise InvalidInputError(f"{field}={text!r} must be 3 numbers apart by commas or "
                                    f"spaces (e.g. {field}=0,0,0.5)", field=field)
        parts.append([float(v) for v in text.replace(",", " ").split()])
    return Transform(origin_matrix(*parts), "rigid")


def _json_options(raw: bytes) -> dict:
    try:
        body = RobotIn.model_validate(json.loads(raw))
    except RecursionError:  # json.loads of arrays or objects nested ~1,000 deep and more
        raise InvalidInputError("body nests too deeply to be parsed (a robot's options are "
                                "an object of a few levels)", field="body") from None
    except ValueError as exc:  # JSON or pydantic: one message naming the field
        errors = getattr(exc, "errors", None)
        if callable(errors) and errors():
            e = errors()[0]
            field = ".".join(str(p) for p in e.get("loc", ())) or "body"
            raise InvalidInputError(f"{field}: {e.get('msg')}", field=field) from None
        raise InvalidInputError(f"body: not valid JSON: {exc}", field="body") from None
    t = body.transform
    if t is not None and "matrix" not in t and ("translation" in t) != ("rotation" in t):
        # a pure translation or a pure rotation: the other part is the identity
        t = {"translation": [0.0, 0.0, 0.0],
             "rotation": {"quaternion": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}, **t}
    T = None if t is None else transform_from_wire(t)
    return {"urdf_text_or_path": body.urdf, "name": body.name, "prefix": body.prefix,
            "parent": body.parent, "transform": T, "initial": body.initial}


@router.post("/robots", response_model=RobotOut, status_code=201,
             dependencies=[Depends(require_write)], openapi_extra=_POST_BODY,
             summary="Add a robot from its URDF: links become frames, joints edges",
             description="Body: the URDF XML (options as query parameters; `xyz` and `rpy` "
                         "give T_parent_root as in a URDF origin), or JSON `{urdf, name, "
                         "prefix, parent, transform, initial}`.")
async def post_robot(request: Request, graph: Graph,
                     name: str | None = Query(None, **ROBOT_NAME_Q),
                     prefix: str = Query("", pattern=PREFIX_PATTERN, max_length=64),
                     parent: str | None = Query(None, **NAME_Q),
                     xyz: str | None = _triple_query("T_parent_root's translation"),
                     rpy: str | None = _triple_query("T_parent_root's roll, pitch, yaw "
                                                     "(radians)")):
    raw = await request.body()  # under the service's body-size limit
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype == "application/json" or ctype.endswith("+json"):
        opts = _json_options(raw)
    else:
        T = _query_transform(xyz, rpy)
        opts = {"urdf_text_or_path": raw, "name": name, "prefix": prefix, "parent": parent,
                "transform": T if parent is not None or T is not None else None}
    if not opts["urdf_text_or_path"]:
        raise InvalidInputError("the body must be the URDF (XML) or JSON with 'urdf'",
                                field="body")
    if isinstance(opts["urdf_text_or_path"], str):
        opts["urdf_text_or_path"] = opts["urdf_text_or_path"].encode("utf-8")  # never a path
    info = await run_in_threadpool(lambda: lib.add_robot(graph, **opts))
    return json_response(robot_to_wire(info), 201)


@router.get("/robots", response_model=RobotsOut, dependencies=[Depends(require_read)],
            summary="Every robot: links, joints, current positions")
def list_robots(graph: Graph):  # (in the thread pool: a joint-state write holds the robots)
    return json_response({"robots": [robot_to_wire(r) for r in lib.robots(graph)]})


@router.get("/robots/{name:path}", response_model=RobotOut,
            dependencies=[Depends(require_read)],
            summary="One robot: links, joints with type, axis, limits, current position")
def get_robot(name: str, graph: Graph):  # (in the thread pool, as list_robots)
    return json_response(robot_to_wire(lib.robot(graph, name)))


@router.delete("/robots/{name:path}", status_code=204,
               dependencies=[Depends(require_write)],
               summary="Remove a robot with its frames and edges")
async def delete_robot(name: str, graph: Graph):
    await run_in_threadpool(lib.remove_robot, graph, name)
    return Response(status_code=204)


@router.put("/joint_states", response_model=JointStatesOut,
            dependencies=[Depends(require_write)], openapi_extra=request_body(JointState),
            summary="A sensor_msgs/JointState: the named joints at its stamp, atomically",
            description="Joint names are the robots' prefixed names (`robot` limits them to "
                        "one robot, whose URDF names then work too). A zero or missing "
                        "`header.stamp` means now. Unknown joints: 404 naming them; a "
                        "position outside its joint's limits: 422 naming joint and limits.")
async def put_joint_states(request: Request, graph: Graph,
                           robot: str | None = Query(None, **ROBOT_NAME_Q),
                           stamp: float | None = Query(None, ge=-STAMP_MAX, le=STAMP_MAX,
                                                       description="Seconds; overrides "
                                                       "header.stamp (the client sends "
                                                       "this)")):
    # parsed and validated in the thread pool (api/jsonbody.py), its size bounded first
    body = await model_body(request, JointState, raw_check=_joint_state_values)
    return await run_in_threadpool(_joint_states, body, graph, robot, stamp)


_joint_state_values = values_check(4 * MAX_STATE + 64,
                                   f"a JointState of at most {MAX_STATE} joints", "",
                                   limit="joints", maximum=MAX_STATE)


def _joint_states(body: JointState, graph, robot: str | None, stamp: float | None):
    positions, header_stamp = joint_state_positions(body.model_dump())
    if stamp is None:
        stamp = time.time() if header_stamp is None else header_stamp
    if robot is not None:
        lib.set_joint_positions(graph, robot, positions, stamp)
        moved = [robot] if positions else []
    else:
        moved = lib.set_joint_states(graph, positions, stamp)
    return json_response({"applied": len(positions), "stamp": stamp, "robots": moved})
