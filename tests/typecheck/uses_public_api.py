"""Type-checked by tests/test_typing.py (never run): the public API as a user writes it."""

from __future__ import annotations

import numpy as np

from framegraph import FrameGraph, Transform
from framegraph.client import AsyncClient, Client
from framegraph.graph import EdgeInfo, LookupResult


def sync_use(c: Client) -> LookupResult:
    c.set_transform("world", "robot", Transform.from_translation([1.0, 0.0, 0.0]))
    points: np.ndarray = c.transform_points("world", "robot", [[0.0, 0.0, 0.0]])
    assert points.shape == (1, 3)
    return c.lookup("world", "robot")


async def async_use(c: AsyncClient) -> LookupResult:
    created: bool = await c.set_transform("world", "robot", Transform.identity())
    edges: list[EdgeInfo] = await c.edges()
    assert created or edges
    async with AsyncClient("http://127.0.0.1:8000") as other:
        await other.health()
    return await c.lookup("world", "robot", wait=1.0)


def local_use(g: FrameGraph) -> np.ndarray:
    T: Transform = g.lookup("a", "b").transform
    return T.inverse().matrix
