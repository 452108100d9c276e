"""The README's library example runs and prints what the README says it does."""

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_library_example_runs_and_its_comments_hold():
    block = next(b for b in _python_blocks() if "FrameGraph()" in b)
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)  # noqa: S102 - our own README
    g = scope["g"]
    res = g.lookup("world", "camera")
    assert res.path == ("world", "table", "camera")
    np.testing.assert_allclose(g.transform_points("world", "camera", [[0.0, 0.0, 1.5]]),
                               [[1.0, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(g.project("image", "world", [[1.0, 0.0, 0.0]]).pixels,
                               [[320.0, 240.0]], atol=1e-9)
    hits = g.backproject("image", [[320, 240]], "world", plane=("table", [0, 0, 1, 0]))
    np.testing.assert_allclose(hits.points, [[1.0, 0.0, 0.0]], atol=1e-9)


def test_moving_lab_example_runs_and_its_comments_hold():
    import framegraph as fg

    block = next(b for b in _python_blocks() if "lab = fg.FrameGraph()" in b)
    lines = block.splitlines()
    # the first statements, up to the reparent, then the comments' claims
    scope: dict = {"fg": fg}
    cut = next(i for i, line in enumerate(lines) if "reparent=True" in line)
    exec(compile("\n".join(lines[:cut]), "README.md", "exec"), scope)  # noqa: S102
    lab = scope["lab"]
    assert lab.lookup("world", "camera").path == ("world", "base", "tool", "camera")
    assert lab.lookup("world", "camera").time_ns == 1_700_000_000_123_456_789
    (loop,) = lab.check_consistency()
    assert loop.edge == ("table", "camera") and loop.translation_error < 1e-12
    try:
        lab.set_transform("table", "tool", fg.Transform.identity())
        raise AssertionError("expected a parent conflict")
    except fg.ParentConflictError as exc:
        assert "'base'" in exc.message
    exec(compile("\n".join(lines[cut:]), "README.md", "exec"), scope)  # noqa: S102
    assert lab.frame("tool").parent == "table" and not lab.edge("world", "table").static


def test_quick_start_has_exactly_two_commands_and_ci_runs_the_test_one():
    text = README.read_text()
    quick = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    commands = re.findall(r"```\n(.*?)\n```", quick, flags=re.S)
    assert len(commands) == 2
    assert "framegraph serve" in commands[0]
    ci = (README.parent / ".ci" / "run").read_text()
    assert commands[1] in ci
