"""Schemathesis against the app's own OpenAPI schema: every operation, bounded and seeded.

Checks: no 5xx, every response matches its documented schema, every status is documented.
Each case runs against a fresh demo graph (so a fuzzed DELETE cannot starve later lookups
and a failure replays on its own), and two thirds of the generated frame names are swapped,
deterministically, for demo frame names so lookups, projections and writes also succeed.
"""

from __future__ import annotations

import os
import zlib

import schemathesis
from schemathesis.config import SchemathesisConfig
from schemathesis.specs.openapi.checks import (
    response_schema_conformance,
    status_code_conformance,
)

from api import Settings, create_app
from api.app import build_graph
from api.routers import (
    export,
    frames,
    geometry,
    health,
    lookup,
    metrics,
    robots,
    ros,
    transforms,
    view,
)
from api.tags import API_PREFIX

# max_wait below schemathesis' 10 s read timeout: a lookup may wait for a frame that never
# comes (hypothesis draws string constants from the project's source, so new code changes
# which names it tries)
SETTINGS = Settings(store=":memory:", demo=True, max_wait=2.0)
APP = create_app(SETTINGS)

DEMO_FRAMES = ("A", "B", "C", "D", "E", "table", "camera", "image")
NAME_FIELDS = {"target", "source", "image", "parent", "child", "frame", "fixed"}

# a .npy body is bytes on the wire: send the generated binary as it is (mostly garbage,
# which must be a 422, never a 500)
schemathesis.serializer.alias("application/x-npy", "application/octet-stream")

# FUZZ_EXAMPLES / FUZZ_SEED widen a run by hand (e.g. FUZZ_EXAMPLES=300); CI keeps the default
CONFIG = SchemathesisConfig.from_dict({
    "seed": int(os.environ.get("FUZZ_SEED", "20240611")),
    "generation": {"max-examples": int(os.environ.get("FUZZ_EXAMPLES", "30")),
                   "deterministic": True},
})
schema = schemathesis.openapi.from_asgi("/openapi.json", APP, config=CONFIG)


def _demo_name(value):
    """A demo frame for two thirds of the strings (chosen by a stable hash), else ``value``."""
    if not isinstance(value, str):
        return value
    h = zlib.crc32(value.encode("utf-8", "surrogatepass"))
    return DEMO_FRAMES[h % len(DEMO_FRAMES)] if h % 3 else value


def _swap_names(obj):
    if isinstance(obj, dict):
        return {k: _demo_name(v) if k in NAME_FIELDS else _swap_names(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_swap_names(v) for v in obj]
    return obj


@schema.hook("map_query")
def _query_names(context, query):
    return _swap_names(query) if isinstance(query, dict) else query


@schema.hook("map_body")
def _body_names(context, body):
    return _swap_names(body)


@schema.hook("map_path_parameters")
def _path_names(context, path_parameters):
    if isinstance(path_parameters, dict) and "name" in path_parameters:
        return {**path_parameters, "name": _demo_name(path_parameters["name"])}
    return path_parameters


@schema.parametrize()
def test_every_operation_conforms(case):
    APP.state.graph = build_graph(SETTINGS)[0]
    case.call_and_validate(checks=[schemathesis.checks.not_a_server_error,
                                   response_schema_conformance, status_code_conformance])


def test_the_schema_covers_every_route():
    """The parametrised test above sees each operation the app serves (none hidden)."""
    fuzzed = {(op.ok().method.upper(), op.ok().path) for op in schema.get_all_operations()}
    served = set()
    for module in (export, frames, geometry, health, lookup, metrics, ros, transforms,
                   robots, view):
        for route in module.router.routes:
            # documented under the versioned prefix (the unversioned paths are aliases)
            path = API_PREFIX + route.path.replace(":path}", "}")
            served |= {(m, path) for m in route.methods - {"HEAD", "OPTIONS"}}
    assert fuzzed == served
    assert len(fuzzed) == 30
