"""framegraph.view_frames, GET /graph.svg and /graph.pdf, and ``framegraph view-frames``.

The pictures are drawn by the real Graphviz ``dot`` (Debian package ``graphviz``; .ci/run
installs it). The SVG is parsed with xml.etree and must name every frame and every line
of every edge label; the expected label values (rates, stamps, residuals) are computed
here from the data written, not read back from the module under test.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import httpx
import numpy as np
import pytest

import framegraph as fg
from framegraph.errors import InvalidInputError, LimitExceededError, ServiceUnavailableError
from framegraph.view_frames import edge_views, frames_dot, render_dot, view_frames
from tests.api_helpers import REPO, expect_error, make_client, running_server

SVG_NS = "{http://www.w3.org/2000/svg}"
HAVE_DOT = shutil.which("dot") is not None
needs_dot = pytest.mark.skipif(not HAVE_DOT and not os.environ.get("CI"),
                               reason="Graphviz 'dot' is not installed (apt-get install graphviz)")

# the redundant calibration table -> camera puts the camera 3 cm off the tree's arm ->
# camera (a pure translation error: its length is the loop's residual whichever frame the
# loop starts at); the tree's rotations agree with it
T_WORLD_TABLE = fg.Transform.from_rpy([0.0, 0.0, 90.0], translation=[1.0, 0.0, 0.0],
                                      degrees=True)
T_WORLD_ARM = fg.Transform.from_translation([0.0, 0.5, 0.0])
T_ARM_CAMERA = fg.Transform.from_rpy([0.0, 0.0, 90.0], translation=[1.0, -0.5, 1.0],
                                     degrees=True)
T_TABLE_CAMERA = fg.Transform.from_translation([0.0, 0.03, 1.0])


def expected_residual() -> tuple[float, float]:
    """(translation, rotation in degrees) of T_camera_world(redundant) @ T_world_camera(tree)."""
    tree = T_WORLD_ARM.matrix @ T_ARM_CAMERA.matrix
    red = T_WORLD_TABLE.matrix @ T_TABLE_CAMERA.matrix
    loop = np.linalg.inv(red) @ tree
    cos = (np.trace(loop[:3, :3]) - 1) / 2
    angle = math.degrees(math.atan2(np.linalg.norm(loop[:3, :3] - loop[:3, :3].T) / math.sqrt(8),
                                    cos))
    return float(np.linalg.norm(loop[:3, 3])), angle


def parse_residual(text: str) -> tuple[float, float]:
    m = re.fullmatch(r"residual ([0-9.e+-]+) / ([0-9.e+-]+) deg", text)
    assert m, text
    return float(m.group(1)), float(m.group(2))


def set_redundant(g, parent: str, child: str, T) -> None:
    """A redundant edge: ``role="redundant"``, or before roles existed a second parent."""
    try:
        g.set_transform(parent, child, T, role="redundant")
    except TypeError:
        g.set_transform(parent, child, T)


def lab_graph() -> fg.FrameGraph:
    g = fg.FrameGraph(cache_duration=1e9)
    g.set_transform("world", "table", T_WORLD_TABLE)
    g.set_transform("world", "arm", T_WORLD_ARM)
    g.set_transform("arm", "camera", T_ARM_CAMERA)
    set_redundant(g, "table", "camera", T_TABLE_CAMERA)
    g.set_transform("image", "camera", fg.Transform.from_intrinsics(500, 500, 320, 240))
    for i, stamp in enumerate([100.0, 100.1, 100.2, 100.3]):  # 10 Hz, 4 samples
        g.set_transform("world", "robot", fg.Transform.from_translation([0.1 * i, 0, 0]),
                        stamp=stamp)
    return g


def svg_texts(svg: bytes) -> list[str]:
    root = ET.fromstring(svg)
    assert root.tag == f"{SVG_NS}svg", root.tag
    return [(t.text or "").strip() for t in root.iter(f"{SVG_NS}text")]


def check_lab_svg(svg: bytes) -> None:
    texts = svg_texts(svg)
    for frame in ("world", "table", "arm", "camera", "image", "robot"):
        assert frame in texts, (frame, texts)
    # the dynamic edge: rate from its four stamps 0.1 s apart, newest stamp, age, buffer
    assert "rigid, dynamic (4 samples)" in texts, texts
    assert "rate 10 Hz" in texts, texts
    assert "newest 100.300" in texts, texts
    assert "buffer 4" in texts, texts
    ages = [t for t in texts if t.startswith("age ")]
    assert len(ages) == 1 and re.fullmatch(r"age [0-9.e+-]+ s( \(stale\))?", ages[0]), ages
    # static edges say so, with their kind; the projection is named
    assert texts.count("static") == 5, texts
    assert "projection" in texts and "rigid" in texts, texts
    # the redundant edge: its residual, computed here with numpy
    assert "rigid, redundant" in texts, texts
    residuals = [parse_residual(x) for x in texts if x.startswith("residual")]
    t, r = expected_residual()
    assert len(residuals) == 1, texts
    assert residuals[0][0] == pytest.approx(t, rel=2e-3) and t == pytest.approx(0.03)
    assert abs(residuals[0][1] - r) < 1e-3, residuals


# ----------------------------------------------------------------------------- DOT text
def test_edge_views_rate_role_residual():
    views = {(v.parent, v.child): v for v in edge_views(lab_graph())}
    robot = views["world", "robot"]
    assert not robot.static and robot.samples == 4 and robot.last_stamp == 100.3
    assert robot.rate == pytest.approx(10.0)
    red = views["table", "camera"]
    assert red.role == "redundant"
    assert red.residual == pytest.approx(expected_residual(), rel=1e-6, abs=1e-6)
    assert {k for k, v in views.items() if v.role == "redundant"} == {("table", "camera")}
    assert views["arm", "camera"].residual is None  # tree edges carry none
    assert views["image", "camera"].kind == "projection"


def test_edge_views_rotation_residual():
    # a redundant edge 2 degrees off about z: the loop's rotation residual, at any start
    g = fg.FrameGraph()
    g.set_transform("world", "arm", fg.Transform.identity())
    g.set_transform("arm", "camera", fg.Transform.from_translation([0.0, 0.0, 1.0]))
    set_redundant(g, "world", "camera", fg.Transform.from_rpy([0, 0, 2.0], [0, 0, 1.0],
                                                              degrees=True))
    red = [v for v in edge_views(g) if v.role == "redundant"]
    assert [(v.parent, v.child) for v in red] in ([("world", "camera")], [("arm", "camera")])
    assert red[0].residual[1] == pytest.approx(2.0, rel=1e-9)
    assert red[0].label_lines()[-1] == f"residual {red[0].residual[0]:.3g} / 2 deg"


def test_frames_dot_dashes_redundant_edges_and_quotes_names():
    g = lab_graph()
    g.set_transform("world", "robot1/base_link.v2", fg.Transform.identity())
    text = frames_dot(g)
    assert text.startswith("digraph frames {") and text.rstrip().endswith("}")
    red = [line for line in text.splitlines() if '"table" -> "camera"' in line]
    assert len(red) == 1 and "style=dashed" in red[0] and "constraint=false" in red[0]
    tree = [line for line in text.splitlines() if '"arm" -> "camera"' in line]
    assert len(tree) == 1 and "dashed" not in tree[0]
    assert '"image" [shape=box]' in text
    assert '"world" -> "robot1/base_link.v2"' in text


def test_a_cleared_dynamic_edge_is_drawn_as_cleared():
    g = lab_graph()
    if not hasattr(g, "clear_dynamic"):
        pytest.skip("this FrameGraph cannot clear dynamic histories yet (issue 9)")
    g.clear_dynamic()
    views = {(v.parent, v.child): v for v in edge_views(g)}
    assert views["world", "robot"].kind == "cleared"
    assert '"world" -> "robot" [label="cleared' in frames_dot(g)


def test_frames_dot_of_an_empty_graph():
    text = frames_dot(fg.FrameGraph())
    assert "->" not in text and text.startswith("digraph")


# ----------------------------------------------------------------------------- rendering
@needs_dot
def test_view_frames_svg_names_every_frame_and_label():
    check_lab_svg(view_frames(lab_graph(), "svg"))


@needs_dot
def test_view_frames_pdf():
    assert view_frames(lab_graph(), "pdf").startswith(b"%PDF")


def test_render_dot_without_graphviz_names_the_package():
    with pytest.raises(ServiceUnavailableError, match="graphviz") as info:
        render_dot("digraph { a -> b }", program="no-such-dot-program")
    assert info.value.details["missing"] == "graphviz"


def test_render_dot_refuses_unknown_formats_and_oversized_text():
    with pytest.raises(InvalidInputError, match="'gif'"):
        render_dot("digraph {}", "gif")
    with pytest.raises(LimitExceededError, match="1000 bytes"):
        render_dot("digraph {" + " " * 2000 + "}", max_bytes=1000)


@needs_dot
def test_render_dot_quotes_graphviz_refusal():
    with pytest.raises(InvalidInputError, match="Graphviz refused"):
        render_dot("digraph { a -> }")


# ----------------------------------------------------------------------------- REST
def _put(c, parent, child, **body):
    r = c.put("/transforms", json={"parent": parent, "child": child, **body})
    assert r.status_code in (200, 201), r.text
    return r


def _put_redundant(c, parent, child, **body):
    r = c.put("/transforms", json={"parent": parent, "child": child, "role": "redundant", **body})
    if r.status_code == 422 and "role" in r.text:  # a service from before edges had roles
        r = c.put("/transforms", json={"parent": parent, "child": child, **body})
    assert r.status_code in (200, 201), r.text


def load_lab(c) -> None:
    """The graph of :func:`lab_graph`, written through the REST API."""
    _put(c, "world", "table", matrix=T_WORLD_TABLE.matrix.tolist())
    _put(c, "world", "arm", matrix=T_WORLD_ARM.matrix.tolist())
    _put(c, "arm", "camera", matrix=T_ARM_CAMERA.matrix.tolist())
    _put_redundant(c, "table", "camera", matrix=T_TABLE_CAMERA.matrix.tolist())
    _put(c, "image", "camera", intrinsics={"fx": 500, "fy": 500, "cx": 320, "cy": 240})
    for i, stamp in enumerate([100.0, 100.1, 100.2, 100.3]):
        _put(c, "world", "robot", translation=[0.1 * i, 0, 0],
             rotation={"quaternion": {"x": 0, "y": 0, "z": 0, "w": 1}}, stamp=stamp)


@needs_dot
@pytest.mark.server
def test_graph_svg_through_a_real_server(tmp_path):
    with running_server(tmp_path, token="w-secret", read_token="r-secret",
                        cache_duration=1e9) as url:
        with httpx.Client(base_url=url, headers={"Authorization": "Bearer w-secret"}) as c:
            load_lab(c)
        expect_error(httpx.get(f"{url}/graph.svg"), 401, "unauthorized")
        r = httpx.get(f"{url}/graph.svg", headers={"Authorization": "Bearer r-secret"})
        assert r.status_code == 200, r.text
        assert r.headers["content-type"] == "image/svg+xml"
        check_lab_svg(r.content)
        # every label of GET /graph.dot is the first line of the edge's label here
        dot = httpx.get(f"{url}/graph.dot", headers={"Authorization": "Bearer r-secret"}).text
        labels = re.findall(r'label="([^"]*)"', dot)
        assert len(labels) == 6, dot
        texts = svg_texts(r.content)
        assert all(label in texts for label in labels), (labels, texts)
        r = httpx.get(f"{url}/graph.pdf", headers={"Authorization": "Bearer r-secret"})
        assert r.status_code == 200 and r.content.startswith(b"%PDF")


def test_graph_svg_without_graphviz_is_503_naming_it(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")  # the real lookup of 'dot' finds nothing
    with make_client() as c:
        _put(c, "world", "robot", matrix=T_WORLD_ARM.matrix.tolist())
        err = expect_error(c.get("/graph.svg"), 503, "unavailable")
    assert "graphviz" in err["message"] and err["missing"] == "graphviz"


# ----------------------------------------------------------------------------- CLI
def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "framegraph", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=60, env=env)


@needs_dot
@pytest.mark.server
def test_cli_view_frames_against_a_server(tmp_path):
    with running_server(tmp_path, read_token="r-secret", cache_duration=1e9) as url:
        with httpx.Client(base_url=url) as c:
            load_lab(c)
        out = tmp_path / "frames.svg"
        done = _cli("view-frames", "-o", str(out), "--url", url, "--token", "r-secret")
        assert done.returncode == 0, done.stderr
        assert str(out) in done.stdout
        check_lab_svg(out.read_bytes())
        pdf = tmp_path / "frames.pdf"
        done = _cli("view-frames", "-o", str(pdf), "--url", url, "--token", "r-secret")
        assert done.returncode == 0 and pdf.read_bytes().startswith(b"%PDF"), done.stderr
        dot = tmp_path / "frames.dot"
        done = _cli("view-frames", "-o", str(dot), "--url", url, "--token", "r-secret")
        assert done.returncode == 0, done.stderr
        assert '"table" -> "camera"' in dot.read_text()


@needs_dot
def test_cli_view_frames_from_a_store(tmp_path):
    from framegraph.store import SQLiteStore

    store_path = tmp_path / "fg.db"
    store = SQLiteStore(str(store_path))
    g = fg.FrameGraph()
    g.journal = store
    g.set_transform("world", "table", T_WORLD_TABLE)
    g.set_transform("table", "cup", fg.Transform.from_translation([0, 0, 0.1]))
    store.close()
    out = tmp_path / "frames.svg"
    done = _cli("view-frames", "-o", str(out), "--store", str(store_path))
    assert done.returncode == 0, done.stderr
    texts = svg_texts(out.read_bytes())
    assert {"world", "table", "cup"} <= set(texts)


def test_cli_view_frames_errors_are_one_line(tmp_path):
    done = _cli("view-frames", "-o", str(tmp_path / "frames.gif"), "--store",
                str(tmp_path / "x.db"))
    assert done.returncode != 0
    assert "framegraph view-frames: error:" in done.stderr and ".svg" in done.stderr
    assert "Traceback" not in done.stderr
    env = {**os.environ, "PATH": "/nonexistent"}
    store = tmp_path / "y.db"
    done = _cli("view-frames", "-o", str(tmp_path / "f.svg"), "--store", str(store), env=env)
    assert done.returncode != 0 and "graphviz" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr


def test_the_docker_image_has_graphviz():
    """The image's one install step adds Debian's graphviz and does not purge it again."""
    text = (REPO / "Dockerfile").read_text().replace("\\\n", " ")
    runs = [line for line in text.splitlines() if line.startswith("RUN ") and "pip install" in line
            and "apt-get install" in line]  # (the other pip step installs the pinned deps)
    assert len(runs) == 1, runs
    commands = [c.strip() for c in runs[0][4:].split("&&")]
    installs = [c for c in commands if c.startswith("apt-get install")]
    assert any("graphviz" in c.split() for c in installs), commands
    assert not any("graphviz" in c for c in commands if "purge" in c or "remove" in c)
    assert "dot -V" in commands  # the build fails if dot is not there
