"""The per-request log line, X-Request-ID, log levels and formats, and that no token is logged
(api/observe.py, api/logs.py)."""

from __future__ import annotations

import json
import logging
import re
from pathlib import Path

import httpx
import pytest
from api_helpers import make_client, running_server
from framegraph_service.logs import JsonFormatter, configure_logging

ACCESS = "framegraph.access"
RIGID = {"translation": [1, 0, 0], "rotation": {"rpy": [0, 0, 0]}}


def access_lines(caplog) -> list[logging.LogRecord]:
    return [r for r in caplog.records if r.name == ACCESS]


def test_one_info_line_per_request_with_method_route_status_duration_and_id(caplog):
    caplog.set_level(logging.INFO, logger=ACCESS)
    with make_client() as c:
        r = c.get("/v1/health", headers={"X-Request-ID": "req-42"})
        assert r.headers["x-request-id"] == "req-42"
        c.get("/frames/missing")
    lines = access_lines(caplog)
    assert len(lines) == 2
    first, second = lines
    assert first.levelno == logging.INFO
    assert (first.method, first.path, first.route, first.status, first.request_id) == \
        ("GET", "/v1/health", "/health", 200, "req-42")
    assert first.duration_ms >= 0
    assert re.fullmatch(r"GET /v1/health 200 \d+\.\dms id=req-42", first.getMessage())
    assert second.status == 404 and second.frames == "missing"


def test_request_ids_are_made_when_missing_or_unsafe(caplog):
    caplog.set_level(logging.INFO, logger=ACCESS)
    with make_client() as c:
        made = c.get("/health").headers["x-request-id"]
        unsafe = c.get("/health", headers={"X-Request-ID": "a b\tc"}).headers["x-request-id"]
        too_long = c.get("/health", headers={"X-Request-ID": "x" * 129}).headers["x-request-id"]
    for rid in (made, unsafe, too_long):
        assert re.fullmatch(r"[0-9a-f]{32}", rid), rid
    assert len({made, unsafe, too_long}) == 3
    assert [r.request_id for r in access_lines(caplog)] == [made, unsafe, too_long]


def test_writes_are_logged_with_their_frames(caplog):
    caplog.set_level(logging.INFO, logger=ACCESS)
    with make_client() as c:
        assert c.put("/transforms", json={"parent": "world", "child": "robot",
                                          **RIGID}).status_code == 201
        body = {"transforms": [{"parent": "robot", "child": f"wheel{i}", **RIGID}
                               for i in range(12)]}
        assert c.post("/v1/transforms/batch", json=body).status_code == 200
        tf = {"transforms": [{"header": {"stamp": {"sec": 5, "nanosec": 0},
                                         "frame_id": "world"}, "child_frame_id": "cam",
                              "transform": {"translation": {"x": 0, "y": 0, "z": 1},
                                            "rotation": {"x": 0, "y": 0, "z": 0, "w": 1}}}]}
        assert c.post("/tf", json=tf).status_code == 200
        assert c.delete("/transforms", params={"parent": "world", "child": "cam"}
                        ).status_code == 204
    put, batch, ros, delete = access_lines(caplog)
    assert put.frames == "world->robot"
    assert batch.frames.startswith("robot->wheel0,robot->wheel1,")
    assert batch.frames.endswith(",(+2 more)")          # 12 edges, 10 named
    assert ros.frames == "world->cam"
    assert delete.frames == "world,cam"
    assert "frames=world->robot" in put.getMessage()


def test_auth_failures_are_warnings_naming_the_frames(caplog):
    caplog.set_level(logging.INFO, logger=ACCESS)
    with make_client(token="w-secret") as c:
        assert c.delete("/transforms", params={"parent": "world", "child": "arm"},
                        headers={"Authorization": "Bearer wrong-guess"}).status_code == 401
        assert c.put("/v1/frames/gripper").status_code == 401
    a, b = access_lines(caplog)
    assert a.levelno == b.levelno == logging.WARNING
    assert a.getMessage().startswith("auth failure: DELETE /transforms 401")
    assert a.frames == "world,arm" and b.frames == "gripper"
    assert "wrong-guess" not in a.getMessage() + b.getMessage()


def test_json_formatter_writes_the_request_fields():
    rec = logging.LogRecord(ACCESS, logging.INFO, __file__, 1, "GET %s 200", ("/health",), None)
    rec.__dict__.update(method="GET", status=200, request_id="r1", duration_ms=1.5)
    out = json.loads(JsonFormatter().format(rec))
    assert out["message"] == "GET /health 200"
    assert (out["level"], out["logger"], out["method"], out["status"], out["request_id"]) == \
        ("info", ACCESS, "GET", 200, "r1")


def test_configure_logging_refuses_unknown_format():
    with pytest.raises(ValueError, match="log format"):
        configure_logging("info", "xml")


# ----------------------------------------------------------------------------- real server
def _server_log(tmp_path: Path) -> str:
    return "\n".join(p.read_text() for p in sorted(tmp_path.glob("server-*.log")))


@pytest.mark.server
def test_no_token_is_ever_logged(tmp_path):
    write, read = "w-5ecret-token-value", "r-5ecret-token-value"
    with running_server(tmp_path, log_level="debug", token=write, read_token=read) as url:
        auth = {"Authorization": f"Bearer {write}"}
        assert httpx.put(f"{url}/v1/transforms", json={"parent": "a", "child": "b", **RIGID},
                         headers=auth).status_code == 201
        assert httpx.get(f"{url}/v1/frames", headers={"Authorization": f"Bearer {read}"}
                         ).status_code == 200
        assert httpx.get(f"{url}/frames", headers={"Authorization": "Bearer not-it-guess"}
                         ).status_code == 401
        assert httpx.put(f"{url}/frames/c", headers={"Authorization": f"Bearer {read}"}
                         ).status_code == 401
        assert httpx.get(f"{url}/metrics", headers=auth).status_code == 200
    log = _server_log(tmp_path)
    assert "PUT /v1/transforms 201" in log and "auth failure: PUT /frames/c 401" in log
    for secret in (write, read, "not-it-guess", "5ecret"):
        assert secret not in log


@pytest.mark.server
def test_json_log_format_and_log_level(tmp_path):
    with running_server(tmp_path / "json", args=("--log-format", "json"),
                        log_level="info") as url:
        r = httpx.get(f"{url}/health", headers={"X-Request-ID": "json-1"})
        assert r.headers["x-request-id"] == "json-1"
    lines = [json.loads(line) for line in _server_log(tmp_path / "json").splitlines()
             if line.startswith("{")]
    mine = [d for d in lines if d.get("request_id") == "json-1"]
    assert len(mine) == 1
    assert mine[0]["logger"] == ACCESS and mine[0]["status"] == 200
    assert mine[0]["path"] == "/health" and mine[0]["level"] == "info"
    with running_server(tmp_path / "quiet", log_level="warning") as url:
        httpx.get(f"{url}/health", headers={"X-Request-ID": "quiet-1"})
        assert httpx.put(f"{url}/frames/x").status_code == 201
    assert "quiet-1" not in _server_log(tmp_path / "quiet")
