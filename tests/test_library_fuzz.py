"""Fuzzing the value layer: bad input to any public function raises only FrameGraphError.

Every function that ``framegraph.__all__`` exports from the kernel and value modules
(quaternions, rotations, homogeneous coordinates) and every public method and
constructor of ``Transform`` and ``Quaternion`` is called with arguments drawn from a
pool of bad (and some good) values: wrong shapes, wrong dtypes (strings, complex,
objects), NaN and infinities, None, ragged lists, huge numbers, arrays where a flag or a
tolerance belongs. Whatever the call does, the only exceptions allowed out are
:class:`framegraph.FrameGraphError` subclasses (e.g. ``InvalidInputError``), never a
bare numpy ``ValueError`` or a ``TypeError``.
"""

from __future__ import annotations

import contextlib
import inspect
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import framegraph as fg
from framegraph import FrameGraphError

VALUE_MODULES = {"framegraph.quaternion", "framegraph.rotations", "framegraph.homogeneous",
                 "framegraph._validation", "framegraph._kernels", "framegraph._scalar",
                 "framegraph._quat_batch"}

BAD = [
    None, "abc", "", "xyz", "XYZ", "xxy", b"xyz", object(), {"a": 1}, 1 + 2j, True, -1, 0,
    0.5, 10**400, float("nan"), float("inf"), 1e308, [], [[1, 2], [3]],
    [[1, 2, 3], [4, 5, 6], [7, 8, None]], [np.nan] * 3, [np.nan] * 4, [1e308] * 4,
    [1e200] * 3, np.ones(3), np.ones(4), np.ones(5), np.zeros(3), np.zeros(4),
    np.ones(4, dtype=int), np.ones((2, 2)), np.ones((2, 3)), np.ones((2, 4)),
    np.ones((3, 3)), np.ones((3, 4)), np.ones((4, 4)), np.ones((2, 3, 4)),
    np.zeros((0, 3)), np.zeros((0, 4)), np.eye(3), -np.eye(3), np.diag([1.0, 1.0, -1.0]),
    np.full((3, 3), np.inf), np.ones((3, 3), dtype=complex), np.array(["a", "b", "c"]),
    np.array([1, 2, 3], dtype=object), np.array([0.0, 0.0, 0.0, 1.0]),
]
"""Arguments to draw from: every kind of wrong, and some right values to mix with them."""


def _functions():
    out = []
    for name in fg.__all__:
        obj = getattr(fg, name)
        if inspect.isfunction(obj) and obj.__module__ in VALUE_MODULES:
            out.append((name, obj))
    return out


_T = fg.Transform.from_rpy([0.1, 0.2, 0.3], translation=[1, 2, 3])
_P = fg.Transform.from_intrinsics(500, 500, 320, 240)
_Q = fg.Quaternion(0, 0, 0, 1)


def _methods():
    out = []
    for cls, instances in ((fg.Transform, (_T, _P)), (fg.Quaternion, (_Q,))):
        out.append((f"{cls.__name__}()", cls))
        for name, raw in vars(cls).items():
            if name.startswith("_"):
                continue
            if isinstance(raw, classmethod):
                out.append((f"{cls.__name__}.{name}", getattr(cls, name)))
            elif inspect.isfunction(raw):
                for i, obj in enumerate(instances):
                    out.append((f"{cls.__name__}.{name}[{i}]", getattr(obj, name)))
    return out


CALLABLES = _functions() + _methods()


def test_the_fuzzed_set_covers_the_value_api():
    names = {n for n, _ in CALLABLES}
    for expected in ("quat_rotate", "quat_slerp", "matrix_from_euler", "to_homogeneous",
                     "check_rotation", "Transform.from_quaternion", "Transform.apply[0]",
                     "Quaternion.slerp[0]"):
        assert expected in names
    assert len(_functions()) >= 40


def _signature(fn):
    sig = inspect.signature(fn)
    positional = [p for p in sig.parameters.values()
                  if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    keywords = [p.name for p in sig.parameters.values() if p.kind is p.KEYWORD_ONLY]
    required = sum(p.default is p.empty for p in positional)
    return positional, required, keywords


def _call(fn, args, kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # GimbalLockWarning, numpy overflow warnings
        with contextlib.suppress(FrameGraphError):  # anything else fails the test
            fn(*args, **kwargs)


@pytest.mark.parametrize(("name", "fn"), CALLABLES, ids=[n for n, _ in CALLABLES])
@settings(max_examples=60)
@given(data=st.data())
def test_bad_input_raises_only_framegraph_errors(name, fn, data):
    positional, required, keywords = _signature(fn)
    n = data.draw(st.integers(required, len(positional)), label="number of arguments")
    args = [data.draw(st.sampled_from(BAD), label=p.name) for p in positional[:n]]
    kwargs = {}
    for key in keywords:
        if data.draw(st.booleans(), label=f"pass {key}"):
            kwargs[key] = data.draw(st.sampled_from(BAD), label=key)
    _call(fn, args, kwargs)


def test_the_issue_example_is_an_invalid_input_error():
    with pytest.raises(fg.InvalidInputError, match=r"q \(2,\) and vectors \(3,\)"):
        fg.quat_rotate(np.ones((2, 4)), np.ones((3, 3)))


@pytest.mark.parametrize("flag", [np.ones(3), "yes", None, 2, np.array([])])
def test_a_flag_that_is_not_a_boolean_is_named(flag):
    with pytest.raises(fg.InvalidInputError, match="degrees must be True or False"):
        fg.rot_z(0.3, degrees=flag)
    with pytest.raises(fg.InvalidInputError, match="scalar_first must be True or False"):
        fg.quat_conjugate([0, 0, 0, 1], scalar_first=flag)
    with pytest.raises(fg.InvalidInputError, match="degrees must be True or False"):
        _T.as_rpy(degrees=flag)


@pytest.mark.parametrize("atol", ["tight", None, -1.0, np.nan, [1e-6]])
def test_a_bad_tolerance_is_named(atol):
    with pytest.raises(fg.InvalidInputError, match="atol"):
        fg.check_rotation(np.eye(3), atol=atol)
    with pytest.raises(fg.InvalidInputError, match="atol"):
        fg.Transform(np.eye(4), atol=atol)


def test_good_flags_and_tolerances_still_work():
    assert np.allclose(fg.rot_z(90, degrees=True), fg.rot_z(np.pi / 2))
    assert np.allclose(fg.rot_z(90, degrees=np.True_), fg.rot_z(np.pi / 2))
    assert np.allclose(fg.rot_z(np.pi / 2, degrees=0), fg.rot_z(np.pi / 2))
    assert fg.quat_is_unit([0, 0, 0, 1.0001], atol=1e-3)
    assert fg.quat_conjugate([1, 0, 0, 0], scalar_first=True).tolist() == [1, 0, 0, 0]
