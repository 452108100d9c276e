"""GET /metrics: Prometheus text, what it counts, and who may read it (api/metrics.py)."""

from __future__ import annotations

import asyncio
import os
import threading
import time

import httpx
import pytest
from api_helpers import expect_error, make_client, running_server
from framegraph_service import Settings, create_app
from prometheus_client.parser import text_string_to_metric_families

from framegraph import FrameGraph, Transform


def samples(text: str) -> dict[tuple[str, tuple], float]:
    """``{(sample name, sorted labels): value}`` of an exposition text (parsed, not grepped)."""
    out = {}
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


def value(text: str, name: str, **labels) -> float | None:
    return samples(text).get((name, tuple(sorted(labels.items()))))


def test_requests_are_counted_by_route_template_and_status():
    with make_client() as c:
        assert c.get("/v1/frames/nowhere").status_code == 404
        assert c.get("/frames/nowhere").status_code == 404
        assert c.put("/v1/frames/here").status_code == 201
        text = c.get("/metrics").text
    route = "/frames/{name:path}"
    # the frame name never becomes a label; both aliases count as the same route
    assert value(text, "framegraph_http_requests_total", method="GET", route=route,
                 status="404") == 2
    assert value(text, "framegraph_http_requests_total", method="PUT", route=route,
                 status="201") == 1
    assert value(text, "framegraph_http_request_duration_seconds_count", method="GET",
                 route=route) == 2
    assert "nowhere" not in text


def test_unknown_routes_share_one_label():
    with make_client() as c:
        c.get("/no/such/route/1")
        c.get("/no/such/route/2")
        text = c.get("/metrics").text
    assert value(text, "framegraph_http_requests_total", method="GET", route="<unmatched>",
                 status="404") == 2


def test_graph_gauges_and_per_edge_figures():
    g = FrameGraph()
    g.set_transform("world", "table", Transform.from_translation([1, 0, 0]))
    g.set_transform("world", "old", Transform.from_translation([0, 0, 1]), 1.0, ttl=0.01)
    time.sleep(0.05)  # 'old' hears nothing for longer than its ttl: stale
    stamps = [100.0, 100.5, 101.0, 102.0]     # 4 samples over 2 s: 1.5 samples per second
    start = time.monotonic()
    for s in stamps:
        g.set_transform("world", "arm", Transform.from_translation([s, 0, 0]), s)
    with make_client(graph=g) as c:
        text = c.get("/metrics").text
    elapsed = time.monotonic() - start
    assert value(text, "framegraph_frames") == len(g) == 4
    assert value(text, "framegraph_edges") == g.edge_count == 3
    assert value(text, "framegraph_dynamic_edges") == 2
    assert value(text, "framegraph_stale_edges") == len(g.stale_edges()) == 1
    assert value(text, "framegraph_edge_rate_hz", parent="world", child="arm") == \
        pytest.approx((len(stamps) - 1) / (stamps[-1] - stamps[0]))
    assert value(text, "framegraph_edge_stale", parent="world", child="old") == 1
    assert value(text, "framegraph_edge_stale", parent="world", child="arm") == 0
    # the age is the time since the newest sample arrived (the graph's monotonic clock)
    age = value(text, "framegraph_edge_age_seconds", parent="world", child="arm")
    assert 0 <= age <= elapsed
    # static edges get no per-edge series
    assert value(text, "framegraph_edge_stale", parent="world", child="table") is None


def test_arrival_delay_of_a_written_sample():
    with make_client() as c:
        stamp = time.time() - 2.0       # a sample stamped 2 s before it is sent
        before = time.time()
        r = c.put("/transforms", json={"parent": "world", "child": "robot",
                                       "translation": [1, 0, 0], "rotation": {"rpy": [0, 0, 0]},
                                       "stamp": stamp})
        after = time.time()
        assert r.status_code == 201, r.text
        text = c.get("/metrics").text
    delay = value(text, "framegraph_edge_delay_seconds", parent="world", child="robot")
    assert before - stamp <= delay <= after - stamp


def test_per_edge_series_are_capped():
    g = FrameGraph()
    for i in range(5):
        g.set_transform("world", f"r{i}", Transform.identity(), 10.0)
    with make_client(graph=g, metrics_max_edges=2) as c:
        text = c.get("/metrics").text
    rows = [k for k in samples(text) if k[0] == "framegraph_edge_stale"]
    assert len(rows) == 2
    assert value(text, "framegraph_edge_series_omitted") == 3


def test_store_commits_and_size(tmp_path):
    db = tmp_path / "fg.db"
    app = create_app(Settings(store=str(db)))
    from starlette.testclient import TestClient

    with TestClient(app) as c:
        for i in range(3):
            body = {"parent": "a", "child": f"b{i}", "translation": [i, 0, 0],
                    "rotation": {"rpy": [0, 0, 0]}}
            assert c.put("/transforms", json=body).status_code == 201
        text = c.get("/metrics").text
        size = sum(os.path.getsize(str(db) + s) for s in ("", "-wal", "-shm")
                   if os.path.exists(str(db) + s))
    assert value(text, "framegraph_store_commit_seconds_count") >= 3
    assert value(text, "framegraph_store_commit_failures_total") == 0
    assert value(text, "framegraph_store_size_bytes") == size > 0


def test_auth_failures_are_counted():
    with make_client(token="w-secret") as c:
        expect_error(c.put("/frames/x"), 401, "unauthorized")
        text = c.get("/metrics").text
    assert value(text, "framegraph_auth_failures_total") == 1
    assert value(text, "framegraph_http_requests_total", method="PUT", route="<unmatched>",
                 status="401") == 1


# ----------------------------------------------------------------------------- access
def test_metrics_need_the_read_token_when_one_is_set():
    with make_client(token="w-secret", read_token="r-secret") as c:
        expect_error(c.get("/metrics"), 401, "unauthorized")
        expect_error(c.get("/v1/metrics"), 401, "unauthorized")
        for tok in ("r-secret", "w-secret"):
            r = c.get("/metrics", headers={"Authorization": f"Bearer {tok}"})
            assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")


def test_metrics_token_reads_metrics_only():
    with make_client(token="w-secret", read_token="r-secret", metrics_token="m-secret") as c:
        m = {"Authorization": "Bearer m-secret"}
        assert c.get("/metrics", headers=m).status_code == 200
        assert c.get("/metrics", headers={"Authorization": "Bearer r-secret"}).status_code \
            == 200
        expect_error(c.get("/metrics"), 401, "unauthorized")
        expect_error(c.get("/frames", headers=m), 401, "unauthorized")
        expect_error(c.put("/frames/x", headers=m), 401, "unauthorized")
    with make_client(metrics_token="m-secret") as c:  # reads open, metrics closed
        assert c.get("/frames").status_code == 200
        expect_error(c.get("/metrics"), 401, "unauthorized")


# ----------------------------------------------------------------------------- real server
@pytest.mark.server
def test_real_server_connections_and_waiting_lookups(tmp_path):
    with running_server(tmp_path) as url:
        started = threading.Event()

        async def wait_and_scrape():
            async with httpx.AsyncClient(base_url=url, timeout=30) as c:
                waiting = asyncio.create_task(c.get("/v1/lookup", params={
                    "target": "world", "source": "late", "wait": 20}))
                for _ in range(400):  # until the waiting lookup is counted
                    text = (await c.get("/metrics")).text
                    if value(text, "framegraph_subscriptions", kind="lookup_wait") == 1:
                        break
                    await asyncio.sleep(0.05)
                started.set()
                open_http = value(text, "framegraph_open_connections", type="http")
                r = await c.put("/transforms", json={"parent": "world", "child": "late",
                                                     "translation": [0, 0, 1],
                                                     "rotation": {"rpy": [0, 0, 0]}})
                assert r.status_code == 201
                answer = await waiting
                after = (await c.get("/metrics")).text
                return text, open_http, answer, after

        text, open_http, answer, after = asyncio.run(wait_and_scrape())
    assert started.is_set()
    assert value(text, "framegraph_subscriptions", kind="lookup_wait") == 1
    assert open_http >= 2          # the waiting lookup and the scrape itself
    assert answer.status_code == 200
    assert value(after, "framegraph_subscriptions", kind="lookup_wait") == 0
