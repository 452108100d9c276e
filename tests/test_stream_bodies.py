"""The stream's publish bodies (``api/bodies.py``): the plain-body fast path gives the
items the pydantic path gives, and leaves everything else (and every error) to it."""

from __future__ import annotations

import numpy as np
import pytest
from framegraph_service import Settings
from framegraph_service.bodies import _plain_items, batch_items, publish_items, put_items
from framegraph_service.schemas import TransformBatch, TransformIn
from hypothesis import given
from hypothesis import strategies as st
from pydantic import ValidationError

from framegraph.errors import FrameGraphError

SETTINGS = Settings()
finite = st.floats(-1e6, 1e6, allow_nan=False)
number = st.one_of(finite, st.integers(-1000, 1000))


def slow(body: dict) -> list[dict]:
    if "transforms" in body:
        return batch_items(TransformBatch.model_validate(body), SETTINGS)
    return put_items(TransformIn.model_validate(body))


def same_items(got: list[dict], want: list[dict]) -> None:
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        assert {k: v for k, v in g.items() if k != "transform"} == \
            {k: v for k, v in w.items() if k != "transform"}
        assert type(g["stamp"]) is type(w["stamp"])
        assert g["transform"].kind is w["transform"].kind
        np.testing.assert_array_equal(g["transform"].matrix, w["transform"].matrix)


def edge(q, t=None, stamp=None, parent="world", child="tool") -> dict:
    body = {"parent": parent, "child": child,
            "rotation": {"quaternion": dict(zip("xyzw", q, strict=True))}}
    if t is not None:
        body["translation"] = t
    if stamp is not None:
        body["stamp"] = stamp
    return body


@given(st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4),
       st.one_of(st.none(), st.lists(number, min_size=3, max_size=3)),
       st.one_of(st.none(), number), st.booleans())
def test_plain_bodies_give_the_items_of_the_pydantic_path(q, t, stamp, batch):
    q = np.array(q)
    q = q / np.linalg.norm(q) if np.linalg.norm(q) > 1e-3 else np.array([0, 0, 0, 1.0])
    plain_as_pydantic(edge([float(v) for v in q], t, stamp), batch)


def plain_as_pydantic(one: dict, batch: bool) -> None:
    """``one`` (alone, or in a batch after another edge) takes the plain path, and gives
    the pydantic path's items."""
    body = {"transforms": [one, edge([0, 0, 0, 1], [1, 2, 3], 2, "tool", "tip")]} \
        if batch else one
    got = _plain_items(body, SETTINGS)
    assert got is not None
    same_items(got, slow(body))
    same_items(publish_items(body, SETTINGS), got)


@given(st.lists(number, min_size=3, max_size=3),
       st.one_of(st.none(), st.lists(number, min_size=3, max_size=3)),
       st.one_of(st.none(), number), st.booleans())
def test_plain_rpy_bodies_give_the_items_of_the_pydantic_path(rpy, t, stamp, batch):
    one = {"parent": "world", "child": "tool", "rotation": {"rpy": rpy}}
    if t is not None:
        one["translation"] = t
    if stamp is not None:
        one["stamp"] = stamp
    plain_as_pydantic(one, batch)


def rpy_edge(rpy, **extra) -> dict:
    return {"parent": "a", "child": "b", "rotation": {"rpy": rpy}, **extra}


BAD = {
    "int-looking string": edge([0, 0, 0, 1], ["1", 0, 0]),
    "bool stamp": edge([0, 0, 0, 1], [0, 0, 0], True),
    "nan translation": edge([0, 0, 0, 1], [float("nan"), 0, 0]),
    "stamp out of range": edge([0, 0, 0, 1], [0, 0, 0], 1e12),
    "not unit": edge([0, 0, 0, 2], [0, 0, 0]),
    "missing w": {"parent": "a", "child": "b", "rotation": {"quaternion": {"x": 0, "y": 0,
                                                                           "z": 0}}},
    "bad name": edge([0, 0, 0, 1], parent="world\n"),
    "name with space": edge([0, 0, 0, 1], parent="my frame"),
    "extra field": {**edge([0, 0, 0, 1]), "colour": "red"},
    "two translations": {"transforms": [edge([0, 0, 0, 1], [0, 0])]},
    "one bad in a batch": {"transforms": [edge([0, 0, 0, 1]), edge([0, 0, 0, 1], None, "x")]},
    "400-digit translation": edge([0, 0, 0, 1], [10**400, 0, 0]),
    "400-digit stamp": edge([0, 0, 0, 1], [0, 0, 0], -(10**400)),
    "rpy of two angles": rpy_edge([0, 1]),
    "rpy with a string": rpy_edge([0, "1", 0]),
    "rpy with nan": rpy_edge([0, float("nan"), 0]),
    "400-digit rpy": rpy_edge([10**400, 0, 0]),
    "rpy as an object": rpy_edge({"r": 0, "p": 0, "y": 0}),
    "rpy and a quaternion": {"parent": "a", "child": "b", "rotation": {
        "rpy": [0, 0, 0], "quaternion": {"x": 0, "y": 0, "z": 0, "w": 1}}},
}


@pytest.mark.parametrize("name", list(BAD))
def test_anything_else_takes_the_full_path_and_its_error(name):
    body = BAD[name]
    assert _plain_items(body, SETTINGS) is None
    with pytest.raises((ValidationError, FrameGraphError)) as want:
        slow(body)
    with pytest.raises(type(want.value)) as got:
        publish_items(body, SETTINGS)
    assert str(got.value) == str(want.value)


def test_other_plain_forms_still_work_through_the_full_path():
    for body in ({"parent": "a", "child": "b", "translation": [1, 0, 0]},
                 rpy_edge([0, 0, 90], degrees=True, stamp=1.5),
                 rpy_edge([0, 0, 1], scale=2.0),
                 {"parent": "a", "child": "b", "translation": [0, 0, 1],
                  "rotation": {"quaternion": {"x": 0, "y": 0, "z": 0, "w": 1}}, "ttl": 2.0}):
        assert _plain_items(body, SETTINGS) is None
        same_items(publish_items(body, SETTINGS), slow(body))


def test_a_batch_over_max_batch_keeps_its_limit_error():
    settings = Settings(max_batch=2)
    body = {"transforms": [edge([0, 0, 0, 1], child=f"c{i}") for i in range(3)]}
    assert _plain_items(body, settings) is None
    with pytest.raises(FrameGraphError, match="max_batch"):
        publish_items(body, settings)
