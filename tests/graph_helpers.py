"""Small builders shared by the graph tests: matrices computed with numpy and scipy."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["rigid", "K_matrix", "close", "item"]


def rigid(rotvec=(0.0, 0.0, 0.0), t=(0.0, 0.0, 0.0)) -> np.ndarray:
    """``[R t; 0 1]`` of a rotation vector and a translation."""
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    m[:3, 3] = t
    return m


def K_matrix(fx=500.0, fy=520.0, cx=320.0, cy=240.0) -> np.ndarray:
    """A 3x4 pinhole projection ``[K | 0]``."""
    P = np.zeros((3, 4))
    P[:, :3] = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    return P


def close(a, b, atol=1e-9):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=atol, rtol=0)


def item(parent, child, t, **extra):
    return {"parent": parent, "child": child, "transform": rigid(t=t), **extra}
