"""Shared test configuration: a deterministic hypothesis profile.

Strategies and numeric assertion helpers live in ``tests/strategies.py``.

The "ci" profile is registered and loaded by default (override with the environment
variable ``HYPOTHESIS_PROFILE``, e.g. ``HYPOTHESIS_PROFILE=thorough``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from hypothesis import HealthCheck, settings

# ``from strategies import ...`` works whether or not tests/ becomes a package, and the
# repository root comes first so ``import framegraph`` loads the real package even where
# a stale editable install only maps it as a namespace (no ``__init__`` exports).
_HERE = Path(__file__).resolve().parent
for _p in (str(_HERE), str(_HERE.parent)):
    if _p in sys.path:
        sys.path.remove(_p)
    sys.path.insert(0, _p)

settings.register_profile(
    "ci",
    derandomize=True,
    deadline=None,
    max_examples=100,
    database=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "thorough",
    deadline=None,
    max_examples=2000,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

