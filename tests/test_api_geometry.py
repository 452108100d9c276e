"""Big JSON bodies of the geometry routes on the real service (``api/routers/geometry.py``,
``api/jsonrows.py``): the answer is written over the parsed rows, piece by piece, and the
body is dropped once parsed, so one request grows the server by about 4x its body (the
float64 rows: 24 bytes per row of one-digit numbers, ~8 bytes of JSON)."""

from __future__ import annotations

from pathlib import Path

import httpx
import numpy as np
import pytest
from api_helpers import expect_error, server_process

from framegraph import FrameGraph, Transform

pytestmark = pytest.mark.server

T_A_CAMERA = Transform.from_rotvec([0.1, -0.2, 0.3], translation=[1.0, 2.0, 3.0])
ROWS = 150_000  # more than two of the pieces (65,536 rows) the answer is written in


def _kib(pid: int, key: str) -> int:
    text = Path(f"/proc/{pid}/status").read_text()
    return int(text.split(f"{key}:")[1].split()[0]) * 1024


def _put_edge(c: httpx.Client) -> None:
    r = c.put("/transforms", json={"parent": "A", "child": "camera",
                                   "matrix": T_A_CAMERA.matrix.tolist()})
    assert r.status_code in (200, 201), r.text


def test_a_big_answer_written_over_its_rows_is_the_librarys(tmp_path):
    rng = np.random.default_rng(7)
    points = rng.normal(size=(ROWS, 3)).round(6)
    planes = np.column_stack([rng.normal(size=(ROWS, 3)), rng.normal(size=ROWS)]).round(6)
    lib = FrameGraph()
    lib.set_transform("A", "camera", T_A_CAMERA)
    with server_process(tmp_path, store=":memory:") as (_proc, url), \
            httpx.Client(base_url=url, timeout=120) as c:
        _put_edge(c)
        for route, field, rows, action in (("/points", "points", points, "apply"),
                                           ("/vectors", "vectors", points, "apply_vectors"),
                                           ("/planes", "planes", planes, "apply_planes")):
            r = c.post(route, json={"target": "A", "source": "camera", field: rows.tolist()})
            assert r.status_code == 200, r.text[:300]
            want = getattr(lib.lookup("A", "camera").transform, action)(rows)
            np.testing.assert_allclose(np.array(r.json()[field]), want, rtol=1e-12, atol=1e-12)
        # an error in a later piece names the row of the whole batch, and changes nothing
        bad = planes.tolist()
        bad[ROWS - 5] = [0.0, 0.0, 0.0, 1.0]
        err = expect_error(c.post("/planes", json={"target": "A", "source": "camera",
                                                   "planes": bad}), 422, "invalid_input")
        assert err["index"] == ROWS - 5 and f"row {ROWS - 5}" in err["message"], err
        body = ('{"target": "A", "source": "camera", "points": ['
                + ",".join(["[1,2,3]"] * (ROWS - 1) + ["[1e999,2,3]"]) + "]}")
        err = expect_error(c.post("/points", content=body,
                                  headers={"Content-Type": "application/json"}),
                           422, "invalid_input")
        assert f"({ROWS - 1}, 0)" in err["message"], err


def test_one_maximal_json_body_grows_the_server_by_about_4x(tmp_path):
    """The densest JSON body, one-digit integers, just under max_json_bytes: before, the
    body, a copy of its rows array and two float64 arrays grew the server by 6.9x."""
    limit = 8 * 1024 * 1024
    head = b'{"target": "A", "source": "camera", "points": ['
    n = (limit - len(head) - 2) // len(b"[1,2,3], ")
    body = head + b", ".join([b"[1,2,3]"] * n) + b"]}"
    with server_process(tmp_path, store=":memory:", max_json_bytes=limit) as (proc, url), \
            httpx.Client(base_url=url, timeout=300) as c:
        _put_edge(c)
        warm = c.post("/points", json={"target": "A", "source": "camera",
                                       "points": [[0.0, 0.0, 1.0]] * 100_000})
        assert warm.status_code == 200
        before = _kib(proc.pid, "VmRSS")
        peak_before = _kib(proc.pid, "VmHWM")
        r = c.post("/points", content=body, headers={"Content-Type": "application/json"})
        assert r.status_code == 200, r.text[:300]
        assert r.content.count(b"[") == n + 1
        growth = max(_kib(proc.pid, "VmHWM"), peak_before) - before
    assert growth < 5 * len(body), (growth / len(body))
