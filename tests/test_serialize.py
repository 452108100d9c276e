"""Snapshots: to_dict / from_dict round-trip exactly, and a snapshot an ordinary write
would refuse is refused whole, naming the frame or edge."""

from __future__ import annotations

import json

import numpy as np
import pytest
from graph_helpers import K_matrix, close, rigid

from framegraph import (
    FrameGraph,
    FrameKind,
    InvalidFrameNameError,
    InvalidInputError,
    InvalidTransformError,
    Transform,
)


# --------------------------------------------------------------------------- 3. from_dict
def _snapshot():
    g = FrameGraph(cache_duration=30.0, max_samples=50, default_ttl=60.0)
    g.add_frame("world", description="the fixed frame")
    g.add_frame("spare_image", "image", "an image with no camera yet")
    g.set_transform("world", "robot", rigid([0, 0, 0.2], [1, 0, 0]), 1.0, ttl=5.0)
    g.set_transform("world", "robot", rigid([0, 0, 0.3], [2, 0, 0]), 2.0)
    g.set_transform("robot", "cam", rigid([0.1, 0, 0], [0, 0, 0.5]))
    g.set_transform("cam_image", "cam", K_matrix(), 1.5)
    g.set_transform("cam_image", "cam", K_matrix(fx=510.0), 2.5)
    return g


def test_from_dict_still_round_trips_exactly():
    g = _snapshot()
    d = g.to_dict()
    h = FrameGraph.from_dict(json.loads(json.dumps(d)))
    assert h.to_dict() == d
    assert h.frame("spare_image").kind is FrameKind.IMAGE
    assert h.default_ttl == 60.0 and h.edge("world", "robot").ttl == 5.0
    close(h.lookup("cam_image", "world", 2.0).matrix, g.lookup("cam_image", "world", 2.0).matrix,
          atol=0)


def _edge(d, parent, child):
    return next(e for e in d["edges"] if (e["parent"], e["child"]) == (parent, child))


class _Recorder:
    def __init__(self):
        self.writes = []

    def write(self, changes):
        self.writes.append(list(changes))


def _refused(d, exc_type, *words, field=None):
    journal = _Recorder()
    with pytest.raises(exc_type) as ei:
        FrameGraph.from_dict(d, journal=journal)
    for word in words:
        assert word in str(ei.value), (word, str(ei.value))
    if field is not None:
        assert ei.value.details.get("field") == field, ei.value.details
    assert journal.writes == []  # nothing was built into the journal either
    return ei.value


def test_from_dict_refuses_an_invalid_frame_name():
    d = _snapshot().to_dict()
    d["frames"].append({"name": "a b", "kind": "spatial", "description": None})
    _refused(d, InvalidFrameNameError, "'a b'")
    d = _snapshot().to_dict()
    _edge(d, "robot", "cam")["child"] = "cam 2"
    _refused(d, InvalidFrameNameError, "'cam 2'", "robot")


def test_from_dict_refuses_an_unknown_frame_kind():
    d = _snapshot().to_dict()
    d["frames"][0]["kind"] = "volumetric"
    _refused(d, InvalidInputError, "volumetric", field="kind")


def test_from_dict_refuses_a_projection_under_a_spatial_parent():
    d = _snapshot().to_dict()
    e = _edge(d, "robot", "cam")
    e["transform"] = Transform(K_matrix()).to_dict()
    err = _refused(d, InvalidTransformError, "robot", "cam", "projection")
    assert (err.details["parent"], err.details["child"]) == ("robot", "cam")


def test_from_dict_refuses_edges_that_break_the_image_rules():
    d = _snapshot().to_dict()
    d["edges"].append({"parent": "spare_image", "child": "world", "static": True,
                       "transform": Transform(rigid(t=[1, 0, 0])).to_dict()})
    _refused(d, InvalidTransformError, "spare_image", "image frame")
    d = _snapshot().to_dict()
    d["frames"] = [f if f["name"] != "cam" else {**f, "kind": "image"} for f in d["frames"]]
    _refused(d, InvalidTransformError, "cam", "image frame")


def test_from_dict_refuses_a_transform_of_the_wrong_kind():
    d = _snapshot().to_dict()
    e = _edge(d, "robot", "cam")
    e["transform"] = {"matrix": np.diag([2.0, 2, 2, 1]).tolist(), "kind": "rigid"}
    _refused(d, InvalidTransformError, "robot", "cam")
    d = _snapshot().to_dict()
    _edge(d, "world", "robot")["samples"][0]["kind"] = "projection"
    _refused(d, InvalidTransformError, "world", "robot")


def test_from_dict_refuses_bad_stamps_and_ttl():
    d = _snapshot().to_dict()
    sample = _edge(d, "world", "robot")["samples"][1]
    sample["stamp_ns"], sample["stamp"] = None, float("nan")
    _refused(d, InvalidInputError, "world", "robot", field="stamp")
    d = _snapshot().to_dict()
    _edge(d, "world", "robot")["samples"][1]["stamp_ns"] = 1.5
    _refused(d, InvalidInputError, "world", "robot", field="stamp_ns")
    d = _snapshot().to_dict()
    _edge(d, "world", "robot")["ttl"] = -1.0
    _refused(d, InvalidInputError, "world", "robot", field="ttl")


def test_from_dict_with_a_journal_leaves_it_attached_and_unwritten():
    journal = _Recorder()
    h = FrameGraph.from_dict(_snapshot().to_dict(), journal=journal)
    assert journal.writes == [] and h.journal is journal
    h.set_transform("world", "extra", rigid(t=[0, 1, 0]))
    assert len(journal.writes) == 1


