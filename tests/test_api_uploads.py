"""``/transforms/uploads`` (api/uploads.py, api/routers/uploads.py) on a real server: a batch
above ``max_batch`` in parts, applied as one atomic write that survives a restart."""

from __future__ import annotations

import httpx
import pytest
from api_helpers import expect_error, running_server

pytestmark = pytest.mark.server

RIGID = {"rotation": {"rpy": [0.0, 0.0, 0.25]}}


def _items(n: int, start: int = 0, parent: str = "root") -> list[dict]:
    return [{"parent": parent, "child": f"c{i}", "translation": [i, 0.5, 0], **RIGID}
            for i in range(start, start + n)]


def _edges(url: str) -> set[tuple[str, str]]:
    return {(e["parent"], e["child"])
            for e in httpx.get(f"{url}/transforms").json()["transforms"]}


def test_parts_apply_only_at_the_commit_and_all_at_once(tmp_path):
    db = tmp_path / "s.db"
    with running_server(tmp_path, store=db, max_batch=10) as url, httpx.Client() as c:
        r = c.post(f"{url}/transforms/uploads")
        assert r.status_code == 201, r.text
        uid = r.json()["id"]
        assert r.json()["items"] == 0 and r.json()["expires_in"] > 0
        for k, start in enumerate(range(0, 25, 10)):
            part = _items(min(10, 25 - start), start)
            r = c.post(f"{url}/transforms/uploads/{uid}", json={"transforms": part})
            assert r.status_code == 200, r.text
            assert r.json()["items"] == min(10 * (k + 1), 25)
            assert _edges(url) == set()  # nothing applied before the commit
        expect_error(c.post(f"{url}/transforms/batch", json={"transforms": _items(11)}),
                     413, "payload_too_large")  # a part is still bounded by max_batch
        r = c.post(f"{url}/transforms/uploads/{uid}/commit")
        assert r.status_code == 200, r.text
        assert r.json()["applied"] == 25 and r.json()["created"] == [True] * 25
        assert _edges(url) == {("root", f"c{i}") for i in range(25)}
        # the commit closed the upload
        expect_error(c.post(f"{url}/transforms/uploads/{uid}/commit"), 404, "upload_not_found")
    with running_server(tmp_path, store=db) as url:  # acknowledged: it survives a restart
        edge = httpx.get(f"{url}/transforms", params={"parent": "root", "child": "c24"}).json()
        assert edge["matrix"][0][3] == 24.0
        assert len(_edges(url)) == 25


def test_a_bad_part_is_refused_and_the_upload_keeps_the_parts_before_it(tmp_path):
    with running_server(tmp_path, max_batch=10) as url, httpx.Client() as c:
        uid = c.post(f"{url}/transforms/uploads").json()["id"]
        assert c.post(f"{url}/transforms/uploads/{uid}",
                      json={"transforms": _items(3)}).json()["items"] == 3
        bad = _items(2, 3)
        bad[1]["rotation"] = {"matrix": [[2, 0, 0], [0, 1, 0], [0, 0, 1]]}
        err = expect_error(c.post(f"{url}/transforms/uploads/{uid}", json={"transforms": bad}),
                           422, "invalid_transform")
        assert "transforms[1]" in err["message"]
        r = c.post(f"{url}/transforms/uploads/{uid}/commit")
        assert r.status_code == 200 and r.json()["applied"] == 3, r.text
        assert _edges(url) == {("root", "c0"), ("root", "c1"), ("root", "c2")}


def test_a_refused_commit_changes_nothing_and_closes_the_upload(tmp_path):
    with running_server(tmp_path, max_batch=10) as url, httpx.Client() as c:
        c.put(f"{url}/transforms", json={"parent": "other", "child": "c7", **RIGID})
        uid = c.post(f"{url}/transforms/uploads").json()["id"]
        c.post(f"{url}/transforms/uploads/{uid}", json={"transforms": _items(10)})
        err = expect_error(c.post(f"{url}/transforms/uploads/{uid}/commit"),
                           409, "parent_conflict")  # c7 has another parent
        assert err["child"] == "c7"
        assert _edges(url) == {("other", "c7")}
        expect_error(c.post(f"{url}/transforms/uploads/{uid}", json={"transforms": _items(1)}),
                     404, "upload_not_found")


def test_discard_and_the_bounds(tmp_path):
    with running_server(tmp_path, max_batch=10, max_uploads=2,
                        max_upload_items=15) as url, httpx.Client() as c:
        a = c.post(f"{url}/transforms/uploads").json()["id"]
        b = c.post(f"{url}/transforms/uploads").json()["id"]
        err = expect_error(c.post(f"{url}/transforms/uploads"), 413, "payload_too_large")
        assert err["limit"] == "max_uploads" and err["maximum"] == 2
        c.post(f"{url}/transforms/uploads/{a}", json={"transforms": _items(10)})
        err = expect_error(c.post(f"{url}/transforms/uploads/{b}",
                                  json={"transforms": _items(6, 10)}), 413, "payload_too_large")
        assert err["limit"] == "max_upload_items" and "nothing was staged" in err["message"]
        assert c.delete(f"{url}/transforms/uploads/{a}").status_code == 204
        expect_error(c.delete(f"{url}/transforms/uploads/{a}"), 404, "upload_not_found")
        # the discarded items no longer count
        assert c.post(f"{url}/transforms/uploads/{b}",
                      json={"transforms": _items(6, 10)}).json()["items"] == 6
        assert _edges(url) == set()
        expect_error(c.post(f"{url}/transforms/uploads/{'0' * 32}/commit"),
                     404, "upload_not_found")
        expect_error(c.post(f"{url}/transforms/uploads/not-an-id/commit"), 422, "invalid_input")


def test_uploads_need_the_write_token(tmp_path):
    with running_server(tmp_path, token="w-secret-upload", read_token="r-secret-upload") as url:
        r = httpx.post(f"{url}/transforms/uploads",
                       headers={"Authorization": "Bearer r-secret-upload"})
        expect_error(r, 401, "unauthorized")
        r = httpx.post(f"{url}/transforms/uploads",
                       headers={"Authorization": "Bearer w-secret-upload"})
        assert r.status_code == 201


def test_an_idle_upload_expires():
    from framegraph_service.uploads import Uploads

    from framegraph.errors import UploadNotFoundError

    now = [0.0]
    up = Uploads(ttl=10.0, max_open=4, max_items=100, clock=lambda: now[0])
    uid = up.open()
    up.add(uid, [{}] * 5)
    now[0] = 9.0
    assert up.add(uid, [{}]) == 6  # a part renews the upload
    now[0] = 19.5
    with pytest.raises(UploadNotFoundError, match="expired after 10 s"):
        up.take(uid)
    assert up.add(up.open(), [{}] * 100) == 100  # its items were released


def test_the_module_example_runs():
    import doctest

    import framegraph_service.uploads as mod

    assert doctest.testmod(mod, raise_on_error=True).attempted >= 3
