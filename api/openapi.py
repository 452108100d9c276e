"""The OpenAPI document's finish: descriptions, examples, and each route's real error codes.

The routes declare their bodies and success responses; :func:`install_openapi` wraps
``app.openapi`` so that the document it builds also has

* a ``description`` for every operation (the route's own, else the one in
  :data:`DESCRIPTIONS`);
* for every operation, only the error statuses it can answer, each listing its codes and
  with one example body per code (:data:`ERROR_CODES`), instead of one table for all;
* ``code`` of the error body as an ``enum`` of every code the service answers;
* success examples made by the library itself on a small graph (:func:`_examples`), so
  they always have the service's real shape.

Paths are looked up without the ``/v1`` prefix, so the table covers the documented
paths and the aliases alike.
"""

from __future__ import annotations

from typing import Any

from framegraph.errors import FrameGraphError

from .errors import STATUS
from .jsonbody import DECLARED
from .tags import API_PREFIX

__all__ = ["install_openapi", "ERROR_CODES", "DESCRIPTIONS", "all_error_codes"]

# codes the HTTP layer itself answers (api/errors.py), besides the library's
_HTTP_CODES = {"not_found": 404, "method_not_allowed": 405, "internal": 500, "http_error": 400}

_READ = ("unauthorized",)
_WRITE = ("unauthorized", "payload_too_large", "store_error")
_LOOKUP = ("frame_not_found", "no_path", "extrapolation", "stale", "not_invertible")
# the graph rewrite's codes: documented where the service knows them
# (framegraph_service.errors.STATUS)
_TREE = ("parent_conflict", "cycle", "edge_kind_conflict", "stamp_too_old")
_SET = ("invalid_input", "invalid_transform", *_TREE)

# (method, path without /v1) -> the error codes the route can answer
ERROR_CODES: dict[tuple[str, str], tuple[str, ...]] = {
    ("GET", "/health"): (),
    ("GET", "/frames"): (*_READ, "invalid_input"),  # (limit, cursor)
    ("GET", "/frames/{name}"): (*_READ, "invalid_input", "frame_not_found"),
    ("PUT", "/frames/{name}"): (*_WRITE, "invalid_input"),
    ("DELETE", "/frames/{name}"): (*_WRITE, "invalid_input", "frame_not_found"),
    ("PUT", "/transforms"): (*_WRITE, *_SET),
    ("POST", "/transforms/batch"): (*_WRITE, *_SET),
    ("GET", "/transforms"): (*_READ, "invalid_input", "frame_not_found", "edge_not_found"),
    ("DELETE", "/transforms"): (*_WRITE, "invalid_input", "frame_not_found",
                                "edge_not_found"),
    ("GET", "/lookup"): (*_READ, "invalid_input", *_LOOKUP),
    ("GET", "/lookup_at"): (*_READ, "invalid_input", *_LOOKUP),
    ("POST", "/points"): (*_READ, "payload_too_large", "invalid_input", *_LOOKUP),
    ("POST", "/vectors"): (*_READ, "payload_too_large", "invalid_input", *_LOOKUP),
    ("POST", "/planes"): (*_READ, "payload_too_large", "invalid_input", *_LOOKUP),
    ("POST", "/project"): (*_READ, "payload_too_large", "invalid_input", *_LOOKUP),
    ("POST", "/backproject"): (*_READ, "payload_too_large", "invalid_input", *_LOOKUP),
    ("POST", "/tf"): (*_WRITE, *_SET),
    ("POST", "/tf_static"): (*_WRITE, *_SET),
    ("GET", "/tf"): (*_READ, "invalid_input", *_LOOKUP),
    ("GET", "/graph"): (*_READ, "invalid_input"),  # (limit, cursor)
    ("GET", "/graph.dot"): (*_READ, "payload_too_large"),  # (more than DOT_MAX_FRAMES)
    ("GET", "/consistency"): (*_READ, "invalid_input"),
    ("GET", "/metrics"): _READ,
    ("GET", "/graph.svg"): (*_READ, "unavailable", "payload_too_large"),
    ("GET", "/graph.pdf"): (*_READ, "unavailable", "payload_too_large"),
    ("POST", "/robots"): (*_WRITE, "invalid_input", "invalid_urdf", "robot_conflict",
                          "joint_limit", *_SET),
    ("GET", "/robots"): _READ,
    ("GET", "/robots/{name}"): (*_READ, "robot_not_found"),
    ("DELETE", "/robots/{name}"): (*_WRITE, "robot_not_found"),
    ("PUT", "/joint_states"): (*_WRITE, "invalid_input", "robot_not_found",
                               "joint_not_found", "joint_limit", *_TREE),
    ("POST", "/transforms/uploads"): _WRITE,
    ("POST", "/transforms/uploads/{upload}"): (*_WRITE, "invalid_input", "invalid_transform",
                                               "upload_not_found"),
    ("POST", "/transforms/uploads/{upload}/commit"): (*_WRITE, *_SET, "upload_not_found"),
    ("DELETE", "/transforms/uploads/{upload}"): (*_WRITE, "invalid_input", "upload_not_found"),
}

_CODE_TEXT = {
    "unauthorized": "a bearer token is required (or the one given is wrong)",
    "payload_too_large": "a configured limit was hit (body size, batch, rows, frames, edges, "
                         "the frames of a /graph.dot)",
    "store_error": "the store could not be written; nothing changed",
    "invalid_input": "a parameter or body field is malformed (the message names it)",
    "invalid_transform": "the transform is not what its kind claims (e.g. not a rotation)",
    "frame_not_found": "a frame of the request does not exist",
    "edge_not_found": "there is no edge parent -> child",
    "no_path": "the frames are not connected",
    "extrapolation": "the time asked is outside a dynamic edge's history",
    "stale": "a dynamic edge on the path heard nothing for longer than its ttl",
    "not_invertible": "the path needs the inverse of a transform that has none",
    "parent_conflict": "the child has another parent (reparent to move it)",
    "cycle": "the edge would close a cycle of tree edges",
    "edge_kind_conflict": "the edge is of another kind (static / dynamic) or role (tree / "
    "redundant); replace=true replaces it",
    "stamp_too_old": "the sample is older than the edge's newest minus cache_duration",
    "unavailable": "Graphviz (the dot program) is not installed",
    "invalid_urdf": "the URDF is not one this service can use (names the element)",
    "robot_conflict": "a link frame, joint or robot name is taken",
    "joint_limit": "a joint position is outside the joint's limits",
    "robot_not_found": "no robot of that name",
    "joint_not_found": "a joint named is not a joint of a robot",
    "upload_not_found": "no open upload of that id (committed, discarded or expired)",
}

_EXAMPLE_MESSAGE = {
    "unauthorized": "this request changes the graph and needs the header 'Authorization: "
                    "Bearer <token>' with the service's write token",
    "frame_not_found": "no frame 'gripper'",
    "no_path": "no path from 'world' to 'moon'",
    "invalid_input": "target: Field required",
}

DESCRIPTIONS: dict[tuple[str, str], str] = {
    ("GET", "/health"): "Liveness: always 200 while the service runs, with the number of "
    "frames and edges. Needs no token (the container's health check calls it).",
    ("GET", "/frames"): "Every frame with its kind (spatial or image), parents, children and "
    "description.",
    ("GET", "/frames/{name}"): "One frame by name (names may contain '/').",
    ("DELETE", "/frames/{name}"): "Remove the frame and every edge that touches it.",
    ("PUT", "/transforms"): "Set the edge parent -> child to T_parent_child: without a stamp "
    "its static value, with a stamp one more sample of its history. 201 when the edge is "
    "new, 200 when it existed. The frames are created as needed.",
    ("POST", "/transforms/batch"): "Set many edges in one transaction: all are applied or "
    "none (the error names the item). At most max_batch items.",
    ("GET", "/transforms"): "Every edge, or the one given by parent and child, with its "
    "matrix, kind, static flag, samples, stamps, ttl, age and staleness.",
    ("DELETE", "/transforms"): "Remove the edge parent -> child (the frames stay).",
    ("GET", "/lookup"): "T_target_source composed along the path between the frames, at "
    "time (seconds) or, omitted, the latest time every dynamic edge of the path has. With "
    "wait, missing frames or data are waited for (up to max_wait seconds).",
    ("GET", "/lookup_at"): "Time travel: the source at source_time seen from the target at "
    "target_time, through a frame fixed over the interval (tf2's advanced lookup).",
    ("POST", "/points"): "Points of source expressed in target: (N, 3) Cartesian or (N, 4) "
    "homogeneous rows, as JSON or as an application/x-npy body.",
    ("POST", "/vectors"): "Directions of source in target (rotation only, no translation).",
    ("POST", "/planes"): "Planes [n, d] of source in target (n' = R n, d' = d - n'.t).",
    ("POST", "/project"): "Pixels and depths of 3D points of source in an image frame (the "
    "camera's intrinsics composed with its pose); points behind the camera are null.",
    ("POST", "/backproject"): "Rays of pixels of an image frame in target, or, with a plane, "
    "where each ray meets it.",
    ("POST", "/tf"): "A tf2_msgs/TFMessage as rosbridge sends it: each TransformStamped is one "
    "sample (header.stamp) of frame_id -> child_frame_id; a new parent re-parents the child, "
    "as in tf2.",
    ("POST", "/tf_static"): "A tf2_msgs/TFMessage of static transforms (/tf_static).",
    ("GET", "/tf"): "T_target_source as a geometry_msgs/TransformStamped (rosbridge JSON).",
    ("GET", "/graph"): "The graph as networkx node-link JSON (nodes are frames, links edges).",
    ("GET", "/graph.dot"): "The graph as Graphviz DOT text (dot -Tsvg renders it).",
    ("GET", "/consistency"): "The residual of every independent loop of the graph: where two "
    "calibrations connect the same frames, how far apart they are (translation, degrees).",
    ("GET", "/graph.svg"): "The frame tree drawn top-down by Graphviz (like ROS's view_frames): "
    "each edge with its rate, newest stamp, age and buffer length; redundant edges dashed "
    "with their residual. 503 when Graphviz is not installed.",
    ("GET", "/graph.pdf"): "The same picture as /graph.svg, as PDF.",
    ("POST", "/robots"): "Add a robot from its URDF (XML body, or JSON with the URDF and "
    "options): links become frames, joints edges set from joint positions.",
    ("GET", "/robots"): "Every robot with its links and joints.",
    ("GET", "/robots/{name}"): "One robot: links, joints with type, axis, limits and position.",
    ("DELETE", "/robots/{name}"): "Remove a robot, its frames and its edges.",
    ("PUT", "/joint_states"): "Set joint positions from a sensor_msgs/JointState, atomically, "
    "at its stamp (lookups interpolate between joint states).",
    ("POST", "/transforms/uploads"): "Open an upload, for a batch above max_batch: send its "
    "parts, then commit them as one atomic write (one store transaction).",
    ("POST", "/transforms/uploads/{upload}"): "Stage one part (at most max_batch transforms; "
    "its schema and transforms are checked now, the tree rules and limits at the commit); "
    "nothing is applied before the commit.",
    ("POST", "/transforms/uploads/{upload}/commit"): "Apply every staged transform at once, "
    "all or none; the upload is closed either way.",
    ("DELETE", "/transforms/uploads/{upload}"): "Discard an upload; nothing is applied.",
}


def all_error_codes() -> list[str]:
    """Every error code the service can answer (the ``enum`` of the error body's ``code``)."""
    codes = set(STATUS) | set(_HTTP_CODES)

    def walk(cls):
        for sub in cls.__subclasses__():
            if sub.code != "error":
                codes.add(sub.code)
            walk(sub)

    walk(FrameGraphError)
    return sorted(codes)


def _status_of(code: str) -> int | None:
    return STATUS.get(code) or _HTTP_CODES.get(code)


def _bare(path: str) -> str:
    path = path[len(API_PREFIX):] if path.startswith(API_PREFIX + "/") else path
    return path.replace("{name:path}", "{name}")


def _error_responses(codes: tuple[str, ...]) -> dict[str, Any]:
    by_status: dict[int, list[str]] = {}
    for code in codes:
        status = _status_of(code)
        if status is not None:  # a code this build of the service does not know yet
            by_status.setdefault(status, []).append(code)
    out = {}
    for status, group in sorted(by_status.items()):
        text = "; ".join(f"`{c}`: {_CODE_TEXT.get(c, c)}" for c in group)
        examples = {c: {"summary": c, "value": {"error": {
            "code": c, "message": _EXAMPLE_MESSAGE.get(c, _CODE_TEXT.get(c, c))}}}
            for c in group}
        out[str(status)] = {"description": text, "content": {"application/json": {
            "schema": {"$ref": "#/components/schemas/ErrorOut"}, "examples": examples}}}
    return out


def _examples() -> dict[tuple[str, str], Any]:
    """Success bodies made by the library on the course notes' demo graph."""
    from framegraph.demo import load_demo
    from framegraph.graph import FrameGraph
    from framegraph.wire import edge_to_wire, frame_to_wire, lookup_to_wire, transform_stamped

    g = load_demo(FrameGraph())
    edge = edge_to_wire(g.edge("A", "B"))
    res = g.lookup("A", "E")
    return {
        ("GET", "/health"): {"status": "ok", "frames": len(g), "edges": g.edge_count},
        ("GET", "/frames/{name}"): frame_to_wire(g.frame("B")),
        ("GET", "/frames"): {"frames": [frame_to_wire(g.frame("A"))]},
        ("PUT", "/transforms"): edge,
        ("GET", "/transforms"): edge,
        ("GET", "/lookup"): lookup_to_wire(res),
        ("GET", "/tf"): transform_stamped(res),
        ("POST", "/points"): {"points": [res.transform.apply([1.0, 0.0, 0.0]).tolist()],
                              "time": None},
        ("GET", "/consistency"): {"loops": []},
    }


def _tidy(value):
    """Example numbers rounded to 9 decimals (no 1.2e-32 where the answer is 0)."""
    if isinstance(value, float):
        return round(value, 9) + 0.0
    if isinstance(value, dict):
        return {k: _tidy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_tidy(v) for v in value]
    return value


def _add_declared_bodies(comps: dict) -> None:
    """The components of the bodies read off the loop (:data:`jsonbody.DECLARED`) that no
    route declares as a parameter, made as FastAPI makes them (pydantic's schema with
    FastAPI's reference template); components FastAPI made already are kept."""
    for name, model in DECLARED.items():
        if name in comps:
            continue
        made = model.model_json_schema(ref_template="#/components/schemas/{model}")
        for inner, inner_schema in made.pop("$defs", {}).items():
            comps.setdefault(inner, inner_schema)
        comps[name] = made


def _finish(schema: dict) -> dict:
    examples = {k: _tidy(v) for k, v in _examples().items()}
    enum = all_error_codes()
    comps = schema.setdefault("components", {}).setdefault("schemas", {})
    _add_declared_bodies(comps)
    if "ErrorBody" in comps:
        comps["ErrorBody"].setdefault("properties", {}).setdefault("code", {})["enum"] = enum
    for path, ops in schema.get("paths", {}).items():
        for method, op in ops.items():
            if not isinstance(op, dict) or "responses" not in op:
                continue
            key = (method.upper(), _bare(path))
            if not op.get("description") and key in DESCRIPTIONS:
                op["description"] = DESCRIPTIONS[key]
            if key in ERROR_CODES:
                responses = {s: r for s, r in op["responses"].items() if s[0] in "123"}
                responses.update(_error_responses(ERROR_CODES[key]))
                if op.get("requestBody") or op.get("parameters"):
                    responses.setdefault("422", _error_responses(("invalid_input",))["422"])
                op["responses"] = responses
            if key in examples:
                for status in ("200", "201"):
                    content = op["responses"].get(status, {}).get("content", {})
                    if "application/json" in content:
                        content["application/json"]["example"] = examples[key]
    return schema


def install_openapi(app) -> None:
    """Make ``app.openapi()`` return the finished document (built once, then cached)."""
    build = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            app.openapi_schema = _finish(build())
        return app.openapi_schema

    app.openapi = openapi
