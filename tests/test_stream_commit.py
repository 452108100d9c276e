"""Group commit (``api/stream/commit.py``): many messages share one durable transaction,
each is acknowledged only once it is committed, and nothing acknowledged is lost to a
``kill -9`` of the server while hundreds of publishes are in flight."""

from __future__ import annotations

import asyncio
import json
import signal
import sqlite3
import threading

import httpx
import pytest
from framegraph_service.stream.commit import GroupCommitter

from framegraph import FrameGraph, Transform
from framegraph.errors import InvalidInputError
from framegraph.store import SQLiteStore
from tests.api_helpers import running_server, server_process
from tests.stream_helpers import TIMEOUT, open_ws

JOINTS = 6


def _item(k: int, joint: int) -> dict:
    return {"parent": "world", "child": f"j{joint}",
            "transform": Transform.from_translation([float(k), 0.0, 0.0]),
            "stamp": float(k + 1)}


def _stored_stamps(path) -> dict[str, float]:
    """What another connection reads from the store file: committed rows only."""
    db = sqlite3.connect(str(path))
    try:
        return {child: stamp for child, stamp in
                db.execute("SELECT child, stamp FROM edges WHERE parent = 'world'")}
    finally:
        db.close()


def test_messages_queued_together_share_a_transaction_acked_after_commit(tmp_path):
    path = tmp_path / "s.db"
    store = SQLiteStore(str(path))
    graph = FrameGraph(journal=store)
    graph.set_transforms([_item(0, j) for j in range(JOINTS)])  # the edges exist
    seen_at_ack: dict[int, float | None] = {}

    async def main() -> GroupCommitter:
        committer = GroupCommitter(graph, max_delay=0.001, max_items=10_000)
        committer.start()
        futs = []
        for k in range(1, 201):
            fut = committer.submit([_item(k, k % JOINTS)])

            def acked(f, k=k):  # the ack is sent from here: the row must be committed
                assert f.result() == [False]
                seen_at_ack[k] = _stored_stamps(path).get(f"j{k % JOINTS}")

            fut.add_done_callback(acked)
            futs.append(fut)
        await asyncio.gather(*futs)
        await committer.stop()
        return committer

    try:
        committer = asyncio.run(main())
    finally:
        store.close()
    assert committer.messages == 200
    assert committer.transactions < 20, "messages queued together did not share commits"
    for k, stamp in seen_at_ack.items():  # the row holds this write or a newer one
        assert stamp is not None and stamp >= k + 1, (k, stamp)
    newest = {j: max(k for k in range(1, 201) if k % JOINTS == j) for j in range(JOINTS)}
    assert _stored_stamps(path) == {f"j{j}": float(k + 1) for j, k in newest.items()}


def test_an_isolated_message_commits_without_waiting_for_company(tmp_path):
    """A message with none before it for a while (a 100 Hz publisher) is committed at once;
    ``max_delay`` (here far longer than the test is given) only holds dense traffic."""
    store = SQLiteStore(str(tmp_path / "s.db"))
    graph = FrameGraph(journal=store)

    async def main():
        committer = GroupCommitter(graph, max_delay=3600.0, max_items=10_000)
        committer.start()
        first = await asyncio.wait_for(committer.submit([_item(0, 0)]), TIMEOUT)
        transactions = committer.transactions
        await committer.stop()
        return first, transactions

    try:
        first, transactions = asyncio.run(main())
    finally:
        store.close()
    assert first == [True] and transactions == 1
    assert _stored_stamps(tmp_path / "s.db") == {"j0": 1.0}


def test_a_bad_message_in_a_shared_transaction_fails_alone(tmp_path):
    store = SQLiteStore(str(tmp_path / "s.db"))
    graph = FrameGraph(journal=store)

    async def main():
        committer = GroupCommitter(graph, max_delay=0.001, max_items=10_000)
        committer.start()
        good = [committer.submit([_item(k, k)]) for k in range(3)]
        bad = committer.submit([{"parent": "world", "child": "world",
                                 "transform": Transform.identity()}])
        more = committer.submit([_item(3, 3)])
        done = await asyncio.gather(*good, bad, more, return_exceptions=True)
        await committer.stop()
        return done

    try:
        done = asyncio.run(main())
    finally:
        store.close()
    assert done[:3] == [[True]] * 3 and done[4] == [True]
    assert isinstance(done[3], InvalidInputError) and "world" in done[3].message
    assert set(_stored_stamps(tmp_path / "s.db")) == {"j0", "j1", "j2", "j3"}


@pytest.mark.server
def test_nothing_acknowledged_is_lost_to_kill_9_mid_stream(tmp_path):
    """Publish 3,000 messages without waiting for acks; kill -9 the server once a few
    hundred are acknowledged; after a restart every edge holds at least the newest
    acknowledged sample of it."""
    store = tmp_path / "fg.db"
    acked: dict[int, int] = {}  # joint -> newest acknowledged k
    with server_process(tmp_path, store=store) as (proc, url), open_ws(url) as ws:
        def publish():
            try:
                for k in range(3000):
                    ws.send(json.dumps({"op": "publish", "id": k, "parent": "world",
                                        "child": f"j{k % JOINTS}",
                                        "translation": [float(k), 0.0, 0.0],
                                        "rotation": {"rpy": [0, 0, 0]}, "stamp": k + 1}))
            except Exception:  # the server is gone: the rest is not acknowledged
                pass

        sender = threading.Thread(target=publish, daemon=True)
        sender.start()
        count = 0
        while count < 400:
            msg = json.loads(ws.recv(timeout=TIMEOUT))
            assert msg["op"] == "ack", msg
            k = msg["id"]
            acked[k % JOINTS] = max(acked.get(k % JOINTS, -1), k)
            count += 1
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        sender.join(TIMEOUT)
    assert count == 400 and len(acked) == JOINTS
    with running_server(tmp_path, store=store) as url:
        for joint, k in acked.items():
            got = httpx.get(f"{url}/lookup", params={"target": "world",
                                                     "source": f"j{joint}"}).json()
            assert got["time"] >= k + 1, (joint, k, got)
            if got["time"] == k + 1:
                assert got["translation"] == [float(k), 0.0, 0.0]
