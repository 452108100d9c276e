"""Hostile and careless requests against the real service (``python -m framegraph serve``).

Body limits per content type before parsing, nested JSON, out-of-range stamps, paginated
whole-graph reads off the event loop, HEAD and ``Allow``, tokens (UTF-8, files, the
process list, the placeholder) and the OpenAPI schema's strictness. Every wait is bounded.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import threading
import time

import httpx
import numpy as np
import pytest
from api_helpers import (
    NPY,
    REPO,
    expect_error,
    free_port,
    make_client,
    npy_body,
    running_server,
)

from framegraph.client import Client

pytestmark = pytest.mark.server

BOUND = 60.0
EYE = np.eye(4).tolist()


@pytest.fixture(scope="module")
def demo_url(tmp_path_factory):
    """One demo server for the tests that read the demo frames or write frames of their
    own (world -> robot) and assert nothing about the rest of the graph."""
    with running_server(tmp_path_factory.mktemp("demo"), demo=True) as url:
        yield url


# ----------------------------------------------------------------------------- body limits
def test_json_bodies_have_their_own_limit_before_parsing(tmp_path):
    limit = 64 * 1024
    with running_server(tmp_path, demo=True, max_json_bytes=limit) as url, \
            httpx.Client(base_url=url, timeout=30) as c:
        rows = np.zeros((limit // 10, 3)).tolist()
        body = json.dumps({"target": "A", "source": "camera", "points": rows}).encode()
        assert len(body) > limit
        err = expect_error(c.post("/points", content=body,
                                  headers={"Content-Type": "application/json"}),
                           413, "payload_too_large")
        assert err["limit"] == "max_json_bytes" and err["maximum"] == limit

        def chunks():  # no Content-Length: counted while streaming
            for i in range(0, len(body), 8192):
                yield body[i:i + 8192]

        expect_error(c.post("/points", content=chunks(),
                            headers={"Content-Type": "application/json"}),
                     413, "payload_too_large")
        # the same rows as .npy go through: that limit is max_body_bytes
        r = c.post("/points", params={"target": "A", "source": "camera"},
                   content=npy_body(np.zeros((limit // 10, 3))),
                   headers={"Content-Type": NPY})
        assert r.status_code == 200, r.text
        # a JSON body is JSON wherever it goes: a .npy content type elsewhere does not help
        expect_error(c.put("/transforms", content=b" " * (limit + 1),
                           headers={"Content-Type": NPY}), 413, "payload_too_large")


# ----------------------------------------------------------------------------- bad input
def _raw(url: str, requests: list[bytes]) -> list[bytes]:
    """Send each request on ONE connection; the status lines + bodies."""
    host, port = url.removeprefix("http://").split(":")
    out = []
    with socket.create_connection((host, int(port)), timeout=30) as s:
        f = s.makefile("rb")
        for req in requests:
            s.sendall(req)
            status = f.readline()
            length = 0
            while (line := f.readline()) not in (b"\r\n", b""):
                if line.lower().startswith(b"content-length:"):
                    length = int(line.split(b":")[1])
            out.append(status + f.read(length))
    return out


def _post(path: str, body: bytes) -> bytes:
    return (b"POST %s HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            b"Content-Length: %d\r\n\r\n%s" % (path.encode(), len(body), body))


@pytest.mark.parametrize("path,field,extra", [
    ("/points", "points", b'"target": "A", "source": "camera"'),
    ("/vectors", "vectors", b'"target": "A", "source": "camera"'),
    ("/planes", "planes", b'"target": "A", "source": "table"'),
    ("/project", "points", b'"image": "image", "source": "table"'),
    ("/backproject", "pixels", b'"image": "image", "target": "A"'),
])
def test_deeply_nested_json_is_a_422_and_keeps_the_connection(demo_url, path, field, extra):
    depth = 1000
    nested = b"[" * depth + b"]" * depth
    body = b"{" + extra + b', "%s": %s}' % (field.encode(), nested)
    ok = _post(path, b"{" + extra + b', "%s": []}' % field.encode())
    answers = _raw(demo_url, [_post(path, body), ok, _post(path, body)])
    assert answers[0].startswith(b"HTTP/1.1 422 "), answers[0][:300]
    assert b'"invalid_input"' in answers[0]
    assert answers[1].split(b" ")[1] in (b"200", b"422"), answers[1][:300]
    assert answers[2].startswith(b"HTTP/1.1 422 ")


def test_stamps_outside_int64_nanoseconds_are_refused_and_lock_nothing(demo_url):
    with httpx.Client(base_url=demo_url, timeout=10) as c:
        for t in ("1e300", "1.8e299", "9.3e9", "-9.3e9"):
            expect_error(c.get("/tf", params={"target": "A", "source": "B", "time": t}),
                         422, "invalid_input")
            expect_error(c.get("/lookup", params={"target": "A", "source": "B", "time": t}),
                         422, "invalid_input")
        body = {"parent": "world", "child": "robot", "matrix": EYE, "stamp": 1e300}
        expect_error(c.put("/transforms", json=body), 422, "invalid_input")
        msg = {"transforms": [{"header": {"stamp": {"sec": 10**12, "nanosec": 0},
                                          "frame_id": "world"}, "child_frame_id": "robot",
                               "transform": {"translation": {"x": 0, "y": 0, "z": 0},
                                             "rotation": {"x": 0, "y": 0, "z": 0, "w": 1}}}]}
        expect_error(c.post("/tf", json=msg), 422, "invalid_input")
        # the edge is not locked: normal stamps are written
        for stamp in (1.0, 2.0):
            r = c.put("/transforms", json={**body, "stamp": stamp})
            assert r.status_code in (200, 201), r.text
        r = c.get("/lookup", params={"target": "world", "source": "robot", "time": 1.5})
        assert r.status_code == 200, r.text


# ----------------------------------------------------------------------------- whole graph
def _fill(c: httpx.Client, frames: int) -> None:
    batch = 5000
    for start in range(0, frames, batch):
        items = [{"parent": "root" if i == 0 else f"f{(i - 1) // 2}", "child": f"f{i}",
                  "matrix": EYE} for i in range(start, min(frames, start + batch))]
        r = c.post("/transforms/batch", json={"transforms": items})
        assert r.status_code == 200, r.text[:300]


def test_frames_and_transforms_page_through_the_whole_graph(tmp_path):
    with running_server(tmp_path, store=":memory:") as url, \
            httpx.Client(base_url=url, timeout=60) as c:
        _fill(c, 250)
        for route, key, expected in (("/frames", "frames", 251), ("/transforms",
                                                                    "transforms", 250)):
            whole = c.get(route).json()
            assert set(whole) == {key} and len(whole[key]) == expected  # the shape of old
            seen, cursor, pages = [], None, 0
            while True:
                params = {"limit": 40} if cursor is None else {"limit": 40, "cursor": cursor}
                page = c.get(route, params=params).json()
                assert len(page[key]) <= 40
                seen += page[key]
                pages += 1
                cursor = page["next_cursor"]
                if cursor is None or pages > 20:
                    break
            assert seen == whole[key] and pages == -(-expected // 40)
            expect_error(c.get(route, params={"cursor": "not-a-cursor"}), 422, "invalid_input")
            expect_error(c.get(route, params={"limit": 0}), 422, "invalid_input")


def test_health_answers_while_a_big_frames_read_runs(tmp_path):
    """/health is answered while the server builds and sends a big /frames (/transforms,
    /graph, /graph.dot) answer: on the event loop, the build would let no other request
    through until the whole answer is out."""
    frames = 30_000
    with running_server(tmp_path, store=":memory:", max_batch=10_000,
                        max_dot_frames=frames + 1) as url, \
            httpx.Client(base_url=url, timeout=120) as c:
        _fill(c, frames)
        host, port = url.removeprefix("http://").split(":")
        for route in ("/frames", "/transforms", "/graph", "/graph.dot"):
            received = threading.Event()
            big = socket.create_connection((host, int(port)), timeout=120)

            def read_answer(big=big, received=received):
                with contextlib.suppress(OSError):
                    while big.recv(1 << 16):  # slowly enough for the answer to take a while
                        time.sleep(0.001)
                received.set()

            reader = threading.Thread(target=read_answer)
            reader.start()
            # the big request reaches the server before any of the /health requests below
            big.sendall(b"GET %s HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
                        % route.encode())
            answered_during = 0
            deadline = time.monotonic() + 120
            while not received.is_set() and time.monotonic() < deadline:
                r = c.get("/health")
                assert r.status_code == 200
                if not received.is_set():
                    answered_during += 1
            reader.join(timeout=120)
            big.close()
            assert answered_during >= 2, (route, answered_during)


# ----------------------------------------------------------------------------- HTTP
def test_head_works_and_405_says_what_is_allowed(demo_url):
    with httpx.Client(base_url=demo_url, timeout=10) as c:
        for path, params in (("/health", {}), ("/frames", {}), ("/transforms", {}),
                             ("/lookup", {"target": "A", "source": "camera"}),
                             ("/frames/A", {})):
            get = c.get(path, params=params)
            head = c.head(path, params=params)
            assert head.status_code == get.status_code == 200, (path, head.status_code)
            assert head.content == b"" and head.headers["content-type"] == \
                get.headers["content-type"]
        r = c.post("/health")
        expect_error(r, 405, "method_not_allowed")
        assert set(r.headers["allow"].split(", ")) == {"GET", "HEAD"}
        r = c.post("/transforms")
        err = expect_error(r, 405, "method_not_allowed")
        assert set(r.headers["allow"].split(", ")) == {"GET", "HEAD", "PUT", "DELETE"}
        assert set(err["allowed"]) == {"GET", "HEAD", "PUT", "DELETE"}
        assert c.get("/health").json()["status"] == "ok"


# ----------------------------------------------------------------------------- tokens
TOKEN = "sëcret-🔑-tõken-à"  # its UTF-8 ends in 0xa0: no str.strip() may touch it


def test_a_utf8_token_from_a_file_works_with_the_client(tmp_path):
    token_file = tmp_path / "token"
    token_file.write_text(TOKEN + "\n", encoding="utf-8")
    read_file = tmp_path / "read-token"
    read_file.write_text("reader-Ω\n", encoding="utf-8")
    with running_server(tmp_path, demo=True, token_file=str(token_file),
                        read_token_file=str(read_file)) as url:
        with Client(url, token=TOKEN) as client:
            client.add_frame("new")
            assert "new" in {f.name for f in client.frames()}
        with Client(url, token="reader-Ω") as reader:
            assert reader.lookup("A", "camera").path[0] == "A"
        r = httpx.put(f"{url}/frames/other",
                      headers={"Authorization": b"Bearer " + TOKEN.encode("latin-1",
                                                                          "replace")})
        expect_error(r, 401, "unauthorized")
        expect_error(httpx.get(f"{url}/frames"), 401, "unauthorized")


def _proc_cmdline(pid: int) -> str:
    with open(f"/proc/{pid}/cmdline", "rb") as f:
        return f.read().replace(b"\0", b" ").decode(errors="replace")


@pytest.mark.skipif(not os.path.exists("/proc/self/cmdline"), reason="needs /proc")
def test_token_flags_do_not_stay_in_the_process_list(tmp_path):
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
    env["PYTHONPATH"] = str(REPO)
    proc = subprocess.Popen([sys.executable, "-m", "framegraph", "serve", "--port", str(port),
                             "--store", ":memory:", "--token", "flag-secret-1",
                             "--read-token", "flag-secret-2", "--log-level", "warning"],
                            cwd=REPO, env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + BOUND
        while time.monotonic() < deadline:
            try:
                httpx.get(f"{url}/health", timeout=1)
                break
            except httpx.TransportError:
                time.sleep(0.1)
        cmdline = _proc_cmdline(proc.pid)
        assert "serve" in cmdline
        assert "flag-secret" not in cmdline, cmdline
        expect_error(httpx.get(f"{url}/frames", timeout=10), 401, "unauthorized")
        r = httpx.get(f"{url}/frames", headers={"Authorization": "Bearer flag-secret-2"})
        assert r.status_code == 200
    finally:
        proc.terminate()
        proc.wait(timeout=BOUND)


@pytest.mark.parametrize("how", ["env", "flag", "file"])
def test_the_placeholder_token_is_refused_at_start(tmp_path, how):
    env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
    env["PYTHONPATH"] = str(REPO)
    cmd = [sys.executable, "-m", "framegraph", "serve", "--port", str(free_port()),
           "--store", ":memory:"]
    if how == "env":
        env["FRAMEGRAPH_TOKEN"] = "change-me"
    elif how == "flag":
        cmd += ["--token", "change-me"]
    else:
        (tmp_path / "t").write_text("change-me\n")
        cmd += ["--token-file", str(tmp_path / "t")]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=BOUND, stdin=subprocess.DEVNULL)
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "placeholder" in lines[0] and ".env.example" in lines[0], lines


# ----------------------------------------------------------------------------- schema
def test_openapi_declares_the_bearer_scheme_and_every_rule(demo_url):
    schema = httpx.get(f"{demo_url}/openapi.json", timeout=10).json()
    docs = httpx.get(f"{demo_url}/docs", timeout=10)
    assert schema["components"]["securitySchemes"]["bearer"] == {
        **schema["components"]["securitySchemes"]["bearer"], "type": "http",
        "scheme": "bearer"}
    assert docs.status_code == 200
    paths = {p.removeprefix("/v1"): v for p, v in schema["paths"].items()}  # documented: /v1
    put = paths["/transforms"]["put"]
    assert {"bearer": []} in put["security"]
    body = schema["components"]["schemas"]["TransformIn"]["properties"]
    assert "pattern" in body["parent"] and "pattern" in body["child"]
    for name in ("lookup", "tf"):
        params = {p["name"]: p["schema"] for p in paths[f"/{name}"]["get"]["parameters"]}
        assert params["time"]["type"] == "number" and "anyOf" not in params["time"]
        assert params["time"]["maximum"] < 1e10
        assert "pattern" in params["target"]
    dot = paths["/graph.dot"]["get"]["responses"]["200"]["content"]
    assert list(dot) == ["text/vnd.graphviz"]


@pytest.mark.parametrize("value", ["1", True, None])
def test_strings_and_booleans_are_not_numbers(value):
    with make_client(demo=True) as c:
        body = {"parent": "world", "child": "x", "translation": [0, 0, value],
                "rotation": {"rpy": [0, 0, 0]}}
        expect_error(c.put("/transforms", json=body), 422, "invalid_input")
        expect_error(c.put("/transforms", json={"parent": "world", "child": "x",
                                                "matrix": EYE, "stamp": value}
                           if value is not None else {"parent": 1, "child": "x",
                                                      "matrix": EYE}),
                     422, "invalid_input")
        r = c.post("/points", json={"target": "A", "source": "camera",
                                    "points": [[0, 0, 0]], "time": "1"})
        expect_error(r, 422, "invalid_input")
        assert "x" not in {f["name"] for f in c.get("/frames").json()["frames"]}


@pytest.mark.parametrize("value, named", [("1", "a string"), (" 1 ", "a string"),
                                          ("1e3", "a string"), (True, "true or false"),
                                          (None, "null"), ({"x": 1}, "an object")])
@pytest.mark.parametrize("route, field, width", [("/points", "points", 3),
                                                 ("/vectors", "vectors", 3),
                                                 ("/planes", "planes", 4)])
def test_geometry_rows_hold_numbers_only(demo_url, value, named, route, field, width):
    """The schema says number: a string (numpy would read "1" as 1.0), a boolean, a null
    (numpy: nan) or an object in a row is refused, naming the row."""
    rows = [[0.0] * width, [1.0] * (width - 1) + [value]]
    with httpx.Client(base_url=demo_url, timeout=30) as c:
        r = c.post(route, json={"target": "A", "source": "camera", field: rows})
        err = expect_error(r, 422, "invalid_input")
        assert err["field"] == field and err["index"] == 1, err
        assert named in err["message"], err


@pytest.mark.parametrize("tokens", [{}, {"token": "write-token-for-the-test"},
                                    {"token": "write-token-for-the-test",
                                     "read_token": "read-token-for-the-test"}])
def test_the_openapi_security_says_which_operations_need_a_token(tmp_path, tokens):
    """Required (``[{"bearer": []}]``) where this service was started with the token that
    access needs, optional (``{}`` too) where it was not; open paths declare none."""
    with running_server(tmp_path, **tokens) as url:
        paths = httpx.get(f"{url}/openapi.json", timeout=30).json()["paths"]
    required, optional = [{"bearer": []}], [{"bearer": []}, {}]
    write = required if "token" in tokens else optional
    read = required if "read_token" in tokens else optional
    assert paths["/v1/transforms"]["put"]["security"] == write
    assert paths["/v1/transforms/batch"]["post"]["security"] == write
    assert paths["/v1/lookup"]["get"]["security"] == read
    assert paths["/v1/points"]["post"]["security"] == read  # geometry computes, reads only
    assert "security" not in paths["/v1/health"]["get"]
    assert paths["/v1/metrics"]["get"]["security"] == read  # (it checks that token itself)
