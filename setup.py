"""Build script for the optional C speedups (everything else is in pyproject.toml).

``framegraph._speedups`` is the quaternion path evaluator and a history's sample
append in C, ``framegraph._ckernels`` the one-pass point transform of
``Transform.apply`` and a robot's joint matrices (both include ``_shepperd.h`` and
``_joint_pose.h``). Both
are optional: without a C compiler the build skips them and framegraph runs the same
math in Python/numpy
(``framegraph.speedups_enabled()`` says which). A failed compile does not fail the
install, but it is said: ``pip install -v`` shows a line starting with
``WARNING: framegraph._speedups was not built`` (or ``framegraph._ckernels``).
"""

import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

# no fused multiply-add: the C loop must give the Python loop's results bit for bit
flags = [] if sys.platform == "win32" else ["-O2", "-ffp-contract=off"]

# numpy's headers (a build requirement, pyproject.toml) let the C code read a 4x4 array's
# data through numpy's own accessors instead of the buffer protocol (see _slots.h); without
# them (an install with no build isolation and no numpy) it uses the buffer protocol.
try:
    import numpy
except ImportError:  # pragma: no cover
    numpy_headers = {}
else:
    numpy_headers = {"include_dirs": [numpy.get_include()],
                     "define_macros": [("FG_NUMPY_HEADERS", "1")]}


class OptionalBuildExt(build_ext):
    """``build_ext`` that reports a failed compile of an optional extension loudly."""

    def run(self):
        try:
            super().run()
        except Exception as exc:  # e.g. no compiler at all (the platform check fails)
            _warn(exc)

    def build_extension(self, ext):
        try:
            super().build_extension(ext)
        except Exception as exc:  # a compile or link error
            if not getattr(ext, "optional", False):
                raise
            _warn(exc, ext.name)


def _warn(exc: BaseException, name: str = "framegraph._speedups") -> None:
    line = (f"WARNING: {name} was not built ({type(exc).__name__}: {exc}); framegraph "
            "will run the same math in Python/numpy (same results, slower). "
            "framegraph.speedups_enabled() returns False.")
    print(line, file=sys.stderr, flush=True)


SPEEDUPS = ["framegraph/_speedups.c", "framegraph/_slots.c", "framegraph/_append.c",
            "framegraph/_walk.c", "framegraph/_robot.c"]

setup(ext_modules=[Extension("framegraph._speedups", SPEEDUPS,
                             depends=["framegraph/_shepperd.h", "framegraph/_slots.h",
                                      "framegraph/_joint_pose.h"],
                             extra_compile_args=flags, optional=True, **numpy_headers),
                   Extension("framegraph._ckernels", ["framegraph/_ckernels.c"],
                             depends=["framegraph/_shepperd.h", "framegraph/_joint_pose.h"],
                             extra_compile_args=flags, optional=True)],
      cmdclass={"build_ext": OptionalBuildExt})
