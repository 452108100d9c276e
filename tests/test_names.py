"""Frame-name suggestions: close names for a missing frame, cheap in any graph."""

from __future__ import annotations

import difflib

import pytest
from graph_helpers import rigid

from framegraph import (
    FrameGraph,
    FrameNotFoundError,
    Transform,
)


# --------------------------------------------------------------------------- 2a. suggestions
def _record_difflib(monkeypatch):
    seen = []
    real = difflib.get_close_matches

    def spy(word, possibilities, *args, **kwargs):
        possibilities = list(possibilities)
        seen.append(len(possibilities))
        return real(word, possibilities, *args, **kwargs)

    monkeypatch.setattr(difflib, "get_close_matches", spy)
    return seen


@pytest.fixture(scope="module")
def big_graph():
    g = FrameGraph()
    T = Transform.from_translation([0.1, 0, 0])
    names = [f"link_{i:05d}" for i in range(6000)]
    items = [("world", n, T) for n in names[:100]]
    items += [(names[i // 60], n, T) for i, n in enumerate(names[100:], start=100)]
    items += [("world", "robot7/camera_left", T), ("robot7/camera_left", "gripper", T)]
    g.set_transforms(items)
    return g


@pytest.mark.parametrize("typo, expected", [
    ("robot7/camera_lef", "robot7/camera_left"),
    ("robot7/camra_left", "robot7/camera_left"),
    ("Robot7/camera_left", "robot7/camera_left"),
    ("gripperr", "gripper"),
    ("link_0123x", "link_01234"),
    ("xink_04321", "link_04321"),
])
def test_suggestions_in_a_large_graph_look_at_few_names(big_graph, monkeypatch, typo, expected):
    seen = _record_difflib(monkeypatch)
    with pytest.raises(FrameNotFoundError) as ei:
        big_graph.lookup("world", typo)
    assert len(big_graph) > 6000
    assert seen and max(seen) <= 500, seen  # never every one of the 6000 names
    suggestions = ei.value.details["suggestions"]
    assert 1 <= len(suggestions) <= 3
    assert expected in suggestions or any(s.startswith(expected[:-1]) for s in suggestions), \
        suggestions
    assert ei.value.details["field"] == "source"


def test_suggestions_in_a_small_graph_still_consider_every_name():
    g = FrameGraph()
    for p, c in (("world", "base_link"), ("base_link", "camera_left"), ("world", "table")):
        g.set_transform(p, c, rigid(t=[1, 0, 0]))
    with pytest.raises(FrameNotFoundError) as ei:
        g.lookup("world", "camera_lefft")
    assert ei.value.details["suggestions"] == ["camera_left"]
    with pytest.raises(FrameNotFoundError) as ei:
        g.frame("tabel")
    assert ei.value.details["suggestions"] == ["table"]
    with pytest.raises(FrameNotFoundError) as ei:
        g.frame("zzzzzz")
    assert ei.value.details["suggestions"] == [] and "did you mean" not in str(ei.value)




def test_suggestions_follow_frames_added_and_removed_after_the_index_was_sorted():
    g = FrameGraph()
    T = Transform.from_translation([0.1, 0, 0])
    g.set_transforms([("world", f"link_{i:04d}", T) for i in range(400)])
    with pytest.raises(FrameNotFoundError):
        g.lookup("world", "nothing_like_it")  # the sorted index is built here
    g.set_transform("world", "robot9/wrist_camera", T)  # added after the sort
    g.remove_frame("link_0007")  # removed after it
    with pytest.raises(FrameNotFoundError) as exc:
        g.lookup("world", "robot9/wrist_camra")
    assert exc.value.details["suggestions"][0] == "robot9/wrist_camera"
    with pytest.raises(FrameNotFoundError) as exc:
        g.lookup("world", "link_0007")
    assert "link_0007" not in exc.value.details["suggestions"]
    for k in range(300):  # many changes since: the index starts again, still right
        g.set_transform("world", f"churn_{k}", T)
        g.remove_frame(f"churn_{k}")
    with pytest.raises(FrameNotFoundError) as exc:
        g.lookup("world", "churn_5")
    assert all(not s.startswith("churn_") for s in exc.value.details["suggestions"])


def test_the_name_index_keeps_no_more_than_a_few_changes_when_never_asked():
    g = FrameGraph()
    T = Transform.from_translation([0.1, 0, 0])
    for k in range(2000):  # names churn; no lookup of a missing frame ever sorts them
        g.set_transform("world", f"tmp_{k}", T)
        g.remove_frame(f"tmp_{k}")
    assert len(g._names._changed) <= 64
