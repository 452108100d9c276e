"""Schemathesis against the app's own OpenAPI schema: every operation, bounded and seeded.

Every check schemathesis has (``--checks all``), on positive and negative data, against
the open service and against one with both tokens set (with the write token, and with
none). One check is narrowed: a schema-valid request may still be refused with a 422 for
one of the rules JSON Schema cannot state (:data:`SEMANTIC`, each listed in the README's
"Security and limits"); any other refusal of schema-valid data fails the run.
Each case runs against a fresh demo graph (so a fuzzed DELETE cannot starve later lookups
and a failure replays on its own), and two thirds of the generated frame names are swapped,
deterministically, for demo frame names so lookups, projections and writes also succeed.
"""

from __future__ import annotations

import os
import re
import zlib

import schemathesis
from framegraph_service import Settings, create_app
from framegraph_service.app import build_graph
from framegraph_service.routers import (
    export,
    frames,
    geometry,
    health,
    lookup,
    metrics,
    robots,
    ros,
    transforms,
    uploads,
    view,
)
from framegraph_service.schemas import FRAME_NAME_PATTERN
from framegraph_service.tags import API_PREFIX
from schemathesis.config import SchemathesisConfig
from schemathesis.core.failures import Failure
from schemathesis.specs.openapi.checks import positive_data_acceptance

SETTINGS = Settings(store=":memory:", demo=True, max_wait=0.5)  # the schema says so
APP = create_app(SETTINGS)
TOKEN, READ_TOKEN = "fuzz-write-token", "fuzz-read-token"
SETTINGS_TOKENS = Settings(store=":memory:", demo=True, max_wait=0.5, token=TOKEN,
                           read_token=READ_TOKEN)
APP_TOKENS = create_app(SETTINGS_TOKENS)

# 422s for schema-valid data that are the service's rules beyond JSON Schema:
# (error code, the error's field, or None for any field)
SEMANTIC = {
    ("invalid_transform", None),  # one transform form; a matrix of its kind; unit quaternion
    ("invalid_input", "quaternion"),  # a ROS quaternion of unit norm
    ("invalid_input", "rotation"),  # exactly one rotation form
    ("invalid_input", "stamp"),  # a /tf sample has a non-zero stamp
    ("invalid_input", "image"),  # project/backproject name an image frame
    ("invalid_input", "cursor"),  # a cursor this service gave out
    ("invalid_input", "parent"), ("invalid_input", "child"),  # both of parent and child
    ("not_invertible", None), ("no_path", None), ("extrapolation", None), ("stale", None),
    ("invalid_input", "kind"),  # a frame with edges keeps its kind
    ("invalid_input", "dynamic"),  # dynamic=true empties every history: no parent or child
    ("invalid_input", "time"),  # time or time_ns, not both
    ("invalid_input", "path"),  # a path starts at the target and ends at the source
    ("invalid_input", "transform"),  # a transform body needs a matrix, rotation, translation...
    ("invalid_urdf", None), ("joint_limit", None),  # a usable URDF; positions within limits
    # as many JointState positions as names (no JSON Schema keyword relates two lengths;
    # the robot body's minLength and the xyz/rpy pattern are in the schema now)
    ("invalid_input", "position"),
}

DEMO_FRAMES = ("A", "B", "C", "D", "E", "table", "camera", "image")
NAME_FIELDS = {"target", "source", "image", "parent", "child", "frame", "fixed"}

# a .npy body is bytes on the wire: send the generated binary as it is (mostly garbage,
# which must be a 422, never a 500)
schemathesis.serializer.alias("application/x-npy", "application/octet-stream")

# FUZZ_EXAMPLES / FUZZ_SEED widen a run by hand (e.g. FUZZ_EXAMPLES=300); CI keeps the default
CONFIG = SchemathesisConfig.from_dict({
    "seed": int(os.environ.get("FUZZ_SEED", "20240611")),
    "generation": {"max-examples": int(os.environ.get("FUZZ_EXAMPLES", "30")),
                   "deterministic": True, "mode": "all"},
})
CONFIG_TOKENS = SchemathesisConfig.from_dict({
    "seed": int(os.environ.get("FUZZ_SEED", "20240611")),
    "generation": {"max-examples": int(os.environ.get("FUZZ_EXAMPLES_TOKENS", "8")),
                   "deterministic": True, "mode": "all"},
})
schema = schemathesis.openapi.from_asgi("/openapi.json", APP, config=CONFIG)
schema_tokens = schemathesis.openapi.from_asgi("/openapi.json", APP_TOKENS,
                                               config=CONFIG_TOKENS)


def _demo_name(value):
    """A demo frame for two thirds of the strings (chosen by a stable hash), else ``value``."""
    if not isinstance(value, str) or not re.match(FRAME_NAME_PATTERN, value):
        return value  # a name the schema forbids stays forbidden (negative cases)
    h = zlib.crc32(value.encode("utf-8", "surrogatepass"))
    return DEMO_FRAMES[h % len(DEMO_FRAMES)] if h % 3 else value


def _swap_names(obj):
    if isinstance(obj, dict):
        return {k: _demo_name(v) if k in NAME_FIELDS else _swap_names(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_swap_names(v) for v in obj]
    return obj


def _query_names(context, query):
    return _swap_names(query) if isinstance(query, dict) else query


def _body_names(context, body):
    return _swap_names(body)


def _path_names(context, path_parameters):
    if isinstance(path_parameters, dict) and "name" in path_parameters:
        return {**path_parameters, "name": _demo_name(path_parameters["name"])}
    return path_parameters


for _s in (schema, schema_tokens):
    _s.hook("map_query")(_query_names)
    _s.hook("map_body")(_body_names)
    _s.hook("map_path_parameters")(_path_names)


def _semantic(response) -> bool:
    if response.status_code not in (404, 409, 422):
        return False
    try:
        err = response.json()["error"]
    except (ValueError, KeyError, TypeError):
        return False
    if err.get("code") in ("frame_not_found", "edge_not_found"):
        return True
    sent = response.request.headers.get("content-type", "")
    if sent.startswith("application/x-npy") and err.get("code") == "invalid_input":
        return True  # a .npy body's bytes: "format: binary" is all JSON Schema can say
    if err.get("code") == "invalid_input" and ("shape" in err
                                               or "inhomogeneous" in err.get("message", "")):
        return True  # rows all of one width (3 or 4 for points)
    if err.get("code") == "invalid_input" and "zero normal" in err.get("message", ""):
        return True  # a plane's normal is not [0, 0, 0]
    field = str(err.get("field") or "").rsplit(".", 1)[-1].split("[")[0]
    return (err.get("code"), None) in SEMANTIC or (err.get("code"), field) in SEMANTIC


@schemathesis.check
def schema_valid_is_accepted(ctx, response, case):
    """positive_data_acceptance, except for the documented rules beyond JSON Schema."""
    try:
        return positive_data_acceptance(ctx, response, case)
    except Failure:
        if _semantic(response):
            return None
        raise


def _validate(case, app, settings, headers=None):
    app.state.graph = build_graph(settings)[0]
    case.call_and_validate(headers=headers, excluded_checks=[positive_data_acceptance],
                           additional_checks=[schema_valid_is_accepted])


@schema.parametrize()
def test_every_operation_conforms(case):
    _validate(case, APP, SETTINGS)


@schema_tokens.parametrize()
def test_every_operation_conforms_with_the_token(case):
    _validate(case, APP_TOKENS, SETTINGS_TOKENS, {"Authorization": f"Bearer {TOKEN}"})


@schema_tokens.parametrize()
def test_every_operation_conforms_without_a_token(case):
    _validate(case, APP_TOKENS, SETTINGS_TOKENS)


def test_the_schema_covers_every_route():
    """The parametrised test above sees each operation the app serves (none hidden)."""
    fuzzed = {(op.ok().method.upper(), op.ok().path) for op in schema.get_all_operations()}
    served = set()
    for module in (export, frames, geometry, health, lookup, metrics, ros, transforms,
                   uploads, robots, view):
        for route in module.router.routes:
            # documented under the versioned prefix (the unversioned paths are aliases)
            path = API_PREFIX + route.path.replace(":path}", "}")
            served |= {(m, path) for m in route.methods - {"HEAD", "OPTIONS"}}
    assert fuzzed == served
    assert len(fuzzed) == 34
