"""Build script for the optional C speedups (everything else is in pyproject.toml).

``framegraph._speedups`` is the quaternion path evaluator in C. It is optional: without
a C compiler the build skips it and framegraph runs the same float math in Python
(``framegraph.speedups_enabled()`` says which).
"""

import sys

from setuptools import Extension, setup

# no fused multiply-add: the C loop must give the Python loop's results bit for bit
flags = [] if sys.platform == "win32" else ["-O2", "-ffp-contract=off"]

setup(ext_modules=[Extension("framegraph._speedups", ["framegraph/_speedups.c"],
                             extra_compile_args=flags, optional=True)])
