"""A damaged store is refused at start, never read as an empty or partial one (store/check.py).

Through ``python -m framegraph serve`` (one line on stderr naming the file and the way to
recover, exit non-zero, the files unchanged) and ``framegraph store check`` / ``store
recover`` (which never delete or modify anything). A read-only store is served with
``/health`` ``degraded`` and an advice that does not say to move it aside.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import pytest
from api_helpers import REPO, free_port, running_server, server_process

from framegraph.graph import FrameGraph
from framegraph.store import SQLiteStore
from framegraph.store.check import scan_wal
from framegraph.transform import Transform

pytestmark = pytest.mark.server

EDGES = 150
BOUND = 60.0


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    return env


def _framegraph(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "framegraph", *args], cwd=REPO, env=_env(),
                          capture_output=True, text=True, timeout=BOUND, **kw)


def _digest(*paths: Path) -> list[str | None]:
    return [hashlib.sha256(p.read_bytes()).hexdigest() if p.exists() else None for p in paths]


@pytest.fixture
def crashed(tmp_path) -> Path:
    """A store with 150 acknowledged edges, as a crash leaves it: the data in its -wal."""
    live = tmp_path / "live" / "store.db"
    live.parent.mkdir()
    store = SQLiteStore(str(live))
    graph = FrameGraph(journal=store)
    for i in range(EDGES):
        graph.set_transform("world", f"f{i}", Transform.from_rpy([0, 0, 0.01 * i], [i, 0, 0]))
    out = tmp_path / "store.db"
    shutil.copyfile(live, out)  # copied while open: what kill -9 leaves behind
    shutil.copyfile(f"{live}-wal", f"{out}-wal")
    store.close()
    assert Path(f"{out}-wal").stat().st_size > 0
    return out


_KILLED = """
import os, signal, sys
from framegraph.graph import FrameGraph
from framegraph.store import SQLiteStore
from framegraph.transform import Transform
graph = FrameGraph(journal=SQLiteStore(sys.argv[1]))
for i in range(int(sys.argv[2])):
    graph.set_transform("world", f"f{i}", Transform.from_rpy([0, 0, 0.01 * i], [i, 0, 0]))
os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.fixture
def killed(tmp_path) -> Path:
    """A store with 150 acknowledged edges whose process was killed (-9) while serving:
    its -wal and SQLite's index of it (-shm) are left beside it."""
    path = tmp_path / "killed.db"
    proc = subprocess.run([sys.executable, "-c", _KILLED, str(path), str(EDGES)], cwd=REPO,
                          env=_env(), capture_output=True, text=True, timeout=BOUND)
    assert proc.returncode == -9, proc.stderr
    assert Path(f"{path}-wal").stat().st_size > 0 and Path(f"{path}-shm").exists()
    return path


def _refused(store: Path) -> str:
    """The server must exit non-zero with ONE stderr line naming the file; files unchanged."""
    files = [store, Path(f"{store}-wal")]
    before = _digest(*files)
    proc = subprocess.run([sys.executable, "-m", "framegraph", "serve", "--port",
                           str(free_port()), "--store", str(store)], cwd=REPO, env=_env(),
                          capture_output=True, text=True, timeout=BOUND,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode != 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert str(store) in lines[0] and "Traceback" not in proc.stderr
    assert _digest(*files) == before, "refusing the store changed its files"
    check = _framegraph("store", "check", str(store))
    assert check.returncode != 0 and str(store) in check.stderr, check
    assert _digest(*files) == before, "store check changed the files"
    return lines[0]


def test_the_crashed_store_itself_is_served_whole(crashed, tmp_path):
    """Control: the WAL beside the file is read, every acknowledged edge is there."""
    check = _framegraph("store", "check", str(crashed))
    assert check.returncode == 0 and f"{EDGES} edges" in check.stdout, check
    with running_server(tmp_path / "logs", store=crashed) as url:
        assert httpx.get(f"{url}/health", timeout=10).json()["edges"] == EDGES


def test_a_zero_byte_store_is_refused(tmp_path):
    empty = tmp_path / "empty.db"
    empty.write_bytes(b"")
    line = _refused(empty)
    assert "empty (0 bytes)" in line


def test_a_bad_header_is_refused(crashed):
    with open(crashed, "r+b") as f:
        f.write(b"not SQLite at al")
    line = _refused(crashed)
    assert "bad header" in line and "framegraph store recover" in line


def test_a_missing_wal_is_refused(crashed):
    os.rename(f"{crashed}-wal", f"{crashed}-wal.elsewhere")
    line = _refused(crashed)
    assert "missing" in line and "-wal" in line


def test_a_damaged_wal_is_refused_and_recovered(crashed, tmp_path):
    wal = Path(f"{crashed}-wal")
    scan = scan_wal(wal)
    assert scan.valid == scan.frames > 10
    frame = 32 + (scan.frames // 2) * (24 + scan.page_size)
    with open(wal, "r+b") as f:  # a flipped run of bytes in a middle frame's page
        f.seek(frame + 24 + 200)
        f.write(b"\xde\xad\xbe\xef" * 4)
    line = _refused(crashed)
    assert "damaged" in line and "committed" in line and "store recover" in line
    before = _digest(crashed, wal)
    out = tmp_path / "recovered.db"
    rec = _framegraph("store", "recover", str(crashed), "--output", str(out))
    assert rec.returncode == 0, rec.stderr
    assert _digest(crashed, wal) == before, "recover changed the damaged store"
    check = _framegraph("store", "check", str(out))
    assert check.returncode == 0, check.stderr
    with running_server(tmp_path / "logs", store=out) as url:
        edges = httpx.get(f"{url}/health", timeout=10).json()["edges"]
    assert 0 < edges < EDGES  # the writes before the damage, no more


def test_a_killed_store_is_served_whole(killed, tmp_path):
    """Control: the WAL agrees with its index, so the store opens with every edge."""
    with running_server(tmp_path / "logs", store=killed) as url:
        assert httpx.get(f"{url}/health", timeout=10).json()["edges"] == EDGES


@pytest.mark.parametrize("ending", ["returns", "raises"])
def test_a_store_left_open_by_a_process_that_ends_is_served_whole(tmp_path, ending):
    """A program that writes through the store and ends without close() (its last line,
    or an exception): SQLite merges and deletes the WAL as the connection goes, so the
    store must have been marked closed on the way out, not refused as a lost WAL."""
    path = tmp_path / "left.db"
    code = _KILLED.replace("os.kill(os.getpid(), signal.SIGKILL)",
                           "raise SystemExit('ended') " if ending == "raises" else "")
    proc = subprocess.run([sys.executable, "-c", code, str(path), str(EDGES)], cwd=REPO,
                          env=_env(), capture_output=True, text=True, timeout=BOUND)
    assert proc.returncode == (1 if ending == "raises" else 0), proc.stderr
    check = _framegraph("store", "check", str(path))
    assert check.returncode == 0, check.stderr
    with running_server(tmp_path / "logs", store=path) as url:
        assert httpx.get(f"{url}/health", timeout=10).json()["edges"] == EDGES


@pytest.mark.parametrize("cut", ["at a frame boundary", "inside a frame"])
def test_a_wal_cut_short_is_refused(killed, cut):
    """A WAL cut between two commits is a valid, shorter WAL to SQLite (it would serve the
    older graph); SQLite's index (-shm) left by the killed process records the last commit."""
    wal = Path(f"{killed}-wal")
    scan = scan_wal(wal)
    assert scan.valid == scan.frames > 10
    keep = 32 + (scan.frames // 2) * (24 + scan.page_size) + (0 if "boundary" in cut else 100)
    with open(wal, "r+b") as f:
        f.truncate(keep)
    line = _refused(killed)
    assert "cut short" in line and "-shm" in line and "store recover" in line


def test_an_empty_wal_is_refused(crashed):
    """The store wrote its 'open' mark through the WAL, so an empty WAL lost every write."""
    Path(f"{crashed}-wal").write_bytes(b"")
    line = _refused(crashed)
    assert "empty" in line and "-wal" in line


def test_an_empty_wal_reset_by_a_truncate_checkpoint_is_served(killed, tmp_path):
    """A backup tool's ``wal_checkpoint(TRUNCATE)`` empties the WAL after moving every
    write into the main file, and resets the index (-shm) to 0 frames: nothing is lost."""
    db = sqlite3.connect(killed, isolation_level=None)
    assert db.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchone()[0] == 0
    shutil.copyfile(killed, tmp_path / "copy.db")  # while that connection holds it open
    shutil.copyfile(f"{killed}-wal", tmp_path / "copy.db-wal")
    shutil.copyfile(f"{killed}-shm", tmp_path / "copy.db-shm")
    db.close()
    assert Path(tmp_path / "copy.db-wal").stat().st_size == 0
    with running_server(tmp_path / "logs", store=tmp_path / "copy.db") as url:
        assert httpx.get(f"{url}/health", timeout=10).json()["edges"] == EDGES


def _store_with_schema(tmp_path, version: str) -> Path:
    """A store, copied while open, whose meta says ``schema_version = version``: the
    change is in its WAL (a read-write close would merge it into the file)."""
    live = tmp_path / "live" / "store.db"
    live.parent.mkdir()
    store = SQLiteStore(str(live))
    FrameGraph(journal=store).add_frame("a")
    other = sqlite3.connect(live, isolation_level=None)
    other.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (version,))
    out = tmp_path / "store.db"
    shutil.copyfile(live, out)
    shutil.copyfile(f"{live}-wal", f"{out}-wal")
    other.close()
    store.close()
    return out


def test_a_store_of_schema_version_0_is_refused_and_kept(tmp_path):
    assert "schema version 0" in _refused(_store_with_schema(tmp_path, "0"))


def test_a_refused_store_keeps_its_wal(tmp_path):
    """A store refused at start (here: a newer schema, written into its WAL) is left as it
    was: SQLite's last read-write connection would merge the WAL into it and delete it."""
    out = _store_with_schema(tmp_path, "99")
    line = _refused(out)  # (it compares the -wal's digest before and after too)
    assert "schema version 99" in line
    assert Path(f"{out}-wal").stat().st_size > 0


def test_a_wrong_schema_version_is_refused(tmp_path):
    path = tmp_path / "versioned.db"
    store = SQLiteStore(str(path))
    FrameGraph(journal=store).add_frame("a")
    store.close()
    db = sqlite3.connect(path)
    with db:
        db.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    db.close()
    line = _refused(path)
    assert "schema version 99" in line


def test_a_store_merged_by_another_program_is_recoverable(crashed, tmp_path):
    """sqlite3 opened and closed the crashed store: the WAL is merged and gone. The start is
    refused (framegraph cannot tell this from a lost WAL), and recover keeps every edge."""
    db = sqlite3.connect(crashed)
    assert db.execute("SELECT count(*) FROM edges").fetchone()[0] == EDGES
    db.close()
    assert not Path(f"{crashed}-wal").exists()
    line = _refused(crashed)
    assert "missing" in line and "store recover" in line
    out = tmp_path / "merged.db"
    assert _framegraph("store", "recover", str(crashed), "-o", str(out)).returncode == 0
    check = _framegraph("store", "check", str(out))
    assert check.returncode == 0 and f"{EDGES} edges" in check.stdout, check


def test_a_clean_store_has_no_wal_left_and_opens(tmp_path):
    path = tmp_path / "clean.db"
    store = SQLiteStore(str(path))
    FrameGraph(journal=store).add_frame("a")
    store.close()
    assert not Path(f"{path}-wal").exists()
    with running_server(tmp_path / "logs", store=path) as url:
        assert httpx.get(f"{url}/health", timeout=10).json()["frames"] == 1


# root ignores file permissions: drop the capabilities that let it (the uid stays 0)
_NO_OVERRIDE = ["setpriv", "--bounding-set=-dac_override,-dac_read_search,-fowner"]


@pytest.mark.skipif(not hasattr(os, "geteuid") or (os.geteuid() == 0
                                                   and shutil.which("setpriv") is None),
                    reason="needs POSIX permissions that apply (setpriv when root)")
def test_a_read_only_store_is_served_degraded(tmp_path):
    top = Path(tempfile.mkdtemp(prefix="framegraph-ro-"))
    try:
        path = top / "ro.db"
        store = SQLiteStore(str(path))
        FrameGraph(journal=store).add_frame("kept")
        store.close()
        os.chmod(path, 0o444)
        os.chmod(top, 0o555)
        prefix = _NO_OVERRIDE if os.geteuid() == 0 else []
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        proc = subprocess.Popen([*prefix, sys.executable, "-m", "framegraph", "serve", "--port",
                                 str(port), "--store", str(path), "--log-level", "warning"],
                                cwd=REPO, env=_env(), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        try:
            health = None
            for _ in range(int(BOUND * 10)):
                if proc.poll() is not None:
                    pytest.fail(f"the server exited: {proc.stdout.read().decode()}")
                try:
                    health = httpx.get(f"{url}/health", timeout=1).json()
                    break
                except httpx.TransportError:
                    time.sleep(0.1)
            assert health is not None
            assert health["status"] == "degraded", health
            assert "read-only" in health["reason"] and "permission" in health["reason"]
            assert health["frames"] == 1  # reads work
            r = httpx.put(f"{url}/frames/new", timeout=10)
            assert r.status_code == 503, r.text
            message = r.json()["error"]["message"]
            assert "permission" in message and "move it aside" not in message
        finally:
            proc.terminate()
            proc.wait(timeout=BOUND)
    finally:
        os.chmod(top, 0o755)
        shutil.rmtree(top, ignore_errors=True)


def test_server_process_helper_still_starts_on_a_new_path(tmp_path):
    """A path that does not exist yet is a new store, as before."""
    with server_process(tmp_path, store=tmp_path / "new.db") as (_proc, url):
        assert httpx.get(f"{url}/health", timeout=10).json()["status"] == "ok"


def test_store_check_says_what_a_path_that_is_no_store_is(tmp_path):
    """A directory, another program's SQLite file, a path in a missing directory: each
    answer says what it is, not a bare error number or a wrong cause."""
    directory = _framegraph("store", "check", str(tmp_path))
    assert directory.returncode != 0 and "is not a file" in directory.stderr, directory
    foreign = tmp_path / "foreign.db"
    db = sqlite3.connect(foreign)
    db.execute("CREATE TABLE t (a)")
    db.commit()
    db.close()
    check = _framegraph("store", "check", str(foreign))
    assert check.returncode != 0 and "not a framegraph store (tables: t)" in check.stderr, check
    missing = tmp_path / "no-such-directory" / "store.db"
    proc = subprocess.run([sys.executable, "-m", "framegraph", "serve", "--port",
                           str(free_port()), "--store", str(missing)], cwd=REPO, env=_env(),
                          capture_output=True, text=True, timeout=BOUND,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode != 0
    assert "does not exist" in proc.stderr and "permission" not in proc.stderr, proc.stderr
