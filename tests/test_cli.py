"""The command line's tools: --version, --help of each, lookup | head, tree of a deep chain,
static, monitor, and load (C loader, progress, staged uploads beyond max_batch, --dry-run)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import httpx
import numpy as np
import pytest
import yaml
from api_helpers import REPO, running_server
from scipy.spatial.transform import Rotation

from framegraph import FrameGraph, Transform
from framegraph.cli import build_parser, main
from framegraph.cli_load import Progress, diff, yaml_loader
from framegraph.cli_tools import static_transform
from framegraph.store import SQLiteStore

RIGID = {"rotation": {"rpy": [0, 0, 0]}}


def cli(*args, input_env=None, **kw) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
    env["PYTHONPATH"] = str(REPO)
    env.update(input_env or {})
    return subprocess.run([sys.executable, "-m", "framegraph", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120, **kw)


def store_graph(path) -> FrameGraph:
    s = SQLiteStore(str(path))
    g = FrameGraph()
    g.apply_changes(s.load())
    s.close()
    return g


# ----------------------------------------------------------------------------- basics
def test_version():
    from framegraph import __version__

    proc = cli("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"framegraph {__version__}"


@pytest.mark.parametrize("command, positionals", [
    ("lookup", ["target", "source"]), ("monitor", ["A", "B"]),
    ("static", ["PARENT", "CHILD", "N"]), ("load", ["file"])])
def test_help_explains_the_positionals(command, positionals):
    sub = build_parser()._subparsers._group_actions[0].choices[command]
    helps = {a.metavar or a.dest: a.help for a in sub._actions if not a.option_strings}
    for name in positionals:
        assert helps.get(name), f"{command} {name} has no help"
    text = sub.format_help()
    assert all(name in text for name in positionals)


@pytest.mark.server
def test_lookup_into_head_ends_quietly(tmp_path):
    with running_server(tmp_path, demo=True) as url:
        env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
        env["PYTHONPATH"] = str(REPO)
        producer = subprocess.Popen(
            [sys.executable, "-m", "framegraph", "lookup", "A", "E", "--watch", "--rate", "200",
             "--url", url], cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        head = subprocess.run(["head", "-n", "3"], stdin=producer.stdout, capture_output=True,
                              text=True, timeout=60)
        producer.stdout.close()
        err = producer.stderr.read().decode()
        code = producer.wait(timeout=60)
    assert head.stdout.startswith("T_A_E  (A <- E)")
    assert err == "", err                     # no "Broken pipe", no traceback
    assert code == 141


@pytest.mark.server
def test_tree_of_a_5000_deep_chain(tmp_path, capsys):
    depth = 5000
    body = {"transforms": [{"parent": f"f{i}", "child": f"f{i + 1}", "translation": [0, 0, 1],
                            **RIGID} for i in range(depth)]}
    with running_server(tmp_path) as url:
        assert httpx.post(f"{url}/transforms/batch", json=body, timeout=120).status_code == 200
        assert main(["tree", "--url", url, "--timeout", "120"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == depth + 1
    assert lines[0] == "f0"
    assert lines[1] == "  f1  (rigid, static)"
    assert lines[-1].endswith(f"[depth {depth}] f{depth}  (rigid, static)")


# ----------------------------------------------------------------------------- static
def test_static_transform_forms():
    T = static_transform([1, 2, 3, 0, 0, 2, 2])          # normalised, as tf2 does
    assert np.allclose(T.matrix[:3, :3], Rotation.from_quat([0, 0, 1, 1]).as_matrix())
    yaw, pitch, roll = 0.3, -0.2, 0.1
    T = static_transform([0, 0, 0, yaw, pitch, roll])
    assert np.allclose(T.matrix[:3, :3],
                       Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix())
    T = static_transform([0, 0, 0, 90, 0, 0], degrees=True)
    assert np.allclose(T.matrix[:3, :3], Rotation.from_euler("z", 90, degrees=True).as_matrix())


def test_static_into_a_store_and_errors(tmp_path):
    db = tmp_path / "s.db"
    proc = cli("static", "world", "camera", "0.1", "0", "1.2", "0", "-1.5", "0",
               "--store", str(db))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("set world -> camera")
    e = store_graph(db).edge("world", "camera")
    assert e.static
    assert np.allclose(e.transform.matrix[:3, 3], [0.1, 0, 1.2])
    assert np.allclose(e.transform.matrix[:3, :3], Rotation.from_euler("y", -1.5).as_matrix())
    bad = cli("static", "world", "x", "1", "2", "3", "4", "5", "--store", str(db))
    assert bad.returncode == 1
    assert "7 numbers" in bad.stderr and "got 5 numbers" in bad.stderr
    zero = cli("static", "world", "x", "0", "0", "0", "0", "0", "0", "0", "--store", str(db))
    assert zero.returncode == 1 and "quaternion" in zero.stderr
    assert "x" not in {f.name for f in store_graph(db).frames()}


@pytest.mark.server
def test_static_against_a_server(tmp_path):
    with running_server(tmp_path) as url:
        assert main(["static", "base", "laser", "1", "0", "0.5", "0", "0", "0.7071068",
                     "0.7071068", "--url", url]) == 0
        edge = httpx.get(f"{url}/transforms", params={"parent": "base", "child": "laser"}).json()
    assert edge["static"]
    want = np.eye(4)
    want[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    want[:3, 3] = [1, 0, 0.5]
    assert np.allclose(edge["matrix"], want, atol=1e-6)


# ----------------------------------------------------------------------------- monitor
@pytest.mark.server
def test_monitor_every_edge_and_a_chain(tmp_path, capsys):
    with running_server(tmp_path, store=":memory:", args=("--demo", "lab")) as url:
        # wait until the player has sent a few samples (rates need two)
        for _ in range(600):
            e = httpx.get(f"{url}/transforms", params={"parent": "arm_base", "child": "link1"})
            if e.json()["samples"] > 3:
                break
        assert main(["monitor", "--count", "1", "--url", url]) == 0
        every = capsys.readouterr().out
        assert main(["monitor", "world", "tool", "--count", "1", "--url", url]) == 0
        pair = capsys.readouterr().out
    rows = {line.split("  ")[0]: line.split() for line in every.splitlines()[1:]}
    assert rows["world -> table"][-1] == "static"
    joint = rows["arm_base -> link1"]
    rate, delay, worst, age = (float(v) for v in joint[3:7])
    assert rate > 0 and delay >= 0 and worst >= delay and age >= 0
    assert joint[-1] == "ok"
    lines = pair.splitlines()
    assert [line.split()[0] for line in lines[1:-1]] == ["world", "arm_mount", "arm_base",
                                                         "link1", "link2", "link3"]
    assert lines[-1].startswith("chain world -> tool: 6 edges (3 dynamic), rate ")
    assert lines[-1].endswith(", ok")


def test_monitor_needs_both_frames_of_a_pair(capsys):
    assert main(["monitor", "world", "--count", "1", "--url", "http://127.0.0.1:9"]) == 1
    assert "give two frames A B" in capsys.readouterr().err


# ----------------------------------------------------------------------------- load
def _cal(path, n, offset=0.0, start=0):
    data = {"transforms": [{"parent": "root", "child": f"c{i}", "translation": [i + offset, 0, 0],
                            **RIGID} for i in range(start, start + n)]}
    # libyaml's emitter when present: the pure-Python one took ~2.4 s for 12,000 transforms
    path.write_text(yaml.dump(data, Dumper=getattr(yaml, "CSafeDumper", yaml.SafeDumper)))
    return path


def test_yaml_loader_is_the_c_one_when_present():
    assert yaml_loader() is getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def test_progress_bar_on_request(tmp_path):
    f = _cal(tmp_path / "cal.yaml", 50)
    proc = cli("load", str(f), "--store", str(tmp_path / "s.db"), "--progress")
    assert proc.returncode == 0, proc.stderr
    assert "reading [" in proc.stderr and "50/50 100%" in proc.stderr
    quiet = cli("load", str(f), "--store", str(tmp_path / "t.db"))  # not a terminal: no bar
    assert quiet.returncode == 0 and quiet.stderr == ""
    dumped = cli("dump", "--store", str(tmp_path / "s.db"), "--progress")
    assert "dumping [" in dumped.stderr and "c49" in dumped.stdout


def test_progress_writes_nothing_when_disabled():
    import io

    out = io.StringIO()
    with Progress(3, "x", enabled=False, stream=out) as p:
        p.update(3)
    assert out.getvalue() == ""


def test_dry_run_shows_changes_and_changes_nothing(tmp_path, capsys):
    db = tmp_path / "s.db"
    assert main(["load", str(_cal(tmp_path / "a.yaml", 3)), "--store", str(db)]) == 0
    data = yaml.safe_load((tmp_path / "a.yaml").read_text())
    data["transforms"][1]["translation"] = [9, 9, 9]         # c1 changes
    data["transforms"].append({"parent": "root", "child": "c7", "translation": [0, 0, 0],
                               **RIGID})                       # c7 is new
    (tmp_path / "b.yaml").write_text(yaml.safe_dump(data))
    capsys.readouterr()
    before = store_graph(db).edge("root", "c1").transform.matrix
    assert main(["load", str(tmp_path / "b.yaml"), "--store", str(db), "--dry-run"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == ("would add 1 edges, change 1, leave 2 unchanged; add 1 frames, change 0")
    assert "  + root -> c7" in out and "  ~ root -> c1" in out
    assert "  = root -> c0" in out and "  = root -> c2" in out and "  + frame c7" in out
    g = store_graph(db)
    assert np.array_equal(g.edge("root", "c1").transform.matrix, before)
    assert "c7" not in {f.name for f in g.frames()}


def test_diff_counts_a_dynamic_edge_as_changed():
    g = FrameGraph()
    g.set_transform("a", "b", Transform.identity(), 1.0)
    from framegraph.wire import edge_to_wire, frame_to_wire

    d = diff([("a", "b", Transform.identity())], [],
             [edge_to_wire(e) for e in g.edges()], [frame_to_wire(f) for f in g.frames()])
    assert d["changed"] == [("a", "b")] and not d["unchanged"]


def test_a_store_load_beyond_max_batch_is_one_transaction(tmp_path):
    db = tmp_path / "s.db"
    f = _cal(tmp_path / "big.yaml", 12_000)               # beyond the service's max_batch
    proc = cli("load", str(f), "--store", str(db))
    assert proc.returncode == 0, proc.stderr
    assert store_graph(db).edge_count == 12_000


@pytest.mark.server
def test_a_server_load_beyond_max_batch_is_one_staged_upload(tmp_path):
    with running_server(tmp_path, max_batch=10) as url:
        f = _cal(tmp_path / "cal.yaml", 25)
        assert main(["load", str(f), "--url", url]) == 0
        edges = httpx.get(f"{url}/transforms").json()["transforms"]
        # the upload was committed and closed: nothing stays staged
        r = httpx.post(f"{url}/transforms/uploads")
        assert r.status_code == 201 and r.json()["items"] == 0
    assert sorted(e["child"] for e in edges) == sorted(f"c{i}" for i in range(25))


@pytest.mark.server
def test_a_server_load_beyond_the_body_limit_goes_in_parts_that_fit(tmp_path):
    # 300 transforms are ~100 KB of JSON: one batch is refused for max_json_bytes (not
    # max_batch), so the tool learns the byte limit and sends parts below it
    with running_server(tmp_path, max_json_bytes=20_000) as url:
        f = _cal(tmp_path / "cal.yaml", 300)
        assert main(["load", str(f), "--url", url]) == 0
        edges = httpx.get(f"{url}/transforms").json()["transforms"]
    assert sorted(e["child"] for e in edges) == sorted(f"c{i}" for i in range(300))
    assert {e["matrix"][0][3] for e in edges} == {float(i) for i in range(300)}


def test_a_part_end_respects_both_the_item_and_the_byte_bound():
    from framegraph.cli_load import _part_end

    sizes = [10] * 20
    assert _part_end(sizes, 0, 5, 10_000) == 5
    assert _part_end(sizes, 0, None, 32 + 70) == 7
    assert _part_end(sizes, 18, 5, 10_000) == 20
    assert _part_end([500], 0, 5, 100) == 1  # one body always goes (the service judges it)


@pytest.mark.server
def test_a_refused_upload_commit_changes_nothing(tmp_path, capsys):
    with running_server(tmp_path, max_batch=10, max_edges=22) as url:
        assert main(["load", str(_cal(tmp_path / "a.yaml", 2)), "--url", url]) == 0
        before = httpx.get(f"{url}/transforms").json()["transforms"]
        frames_before = httpx.get(f"{url}/frames").json()["frames"]
        # c0 and c1 change, c2..c24 are new: the commit of all 25 passes max_edges
        capsys.readouterr()
        assert main(["load", str(_cal(tmp_path / "b.yaml", 25, offset=5.0)), "--url", url]) == 1
        err = capsys.readouterr().err
        after = httpx.get(f"{url}/transforms").json()["transforms"]
        frames_after = httpx.get(f"{url}/frames").json()["frames"]
    assert "max_edges" in err or "at most 22 edges" in err
    key = lambda e: (e["parent"], e["child"])  # noqa: E731
    assert sorted(map(key, after)) == sorted(map(key, before))
    for old, new in zip(sorted(before, key=key), sorted(after, key=key), strict=True):
        assert np.allclose(old["matrix"], new["matrix"])
    assert sorted(f["name"] for f in frames_after) == sorted(f["name"] for f in frames_before)


def test_load_json_still_works(tmp_path):
    f = tmp_path / "cal.json"
    f.write_text(json.dumps({"transforms": [{"parent": "a", "child": "b",
                                             "translation": [1, 2, 3], **RIGID}]}))
    assert main(["load", str(f), "--store", str(tmp_path / "s.db")]) == 0
