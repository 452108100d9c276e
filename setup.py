"""Build script for the optional C speedups (everything else is in pyproject.toml).

``framegraph._speedups`` is the quaternion path evaluator in C. It is optional: without
a C compiler the build skips it and framegraph runs the same float math in Python
(``framegraph.speedups_enabled()`` says which). A failed compile does not fail the
install, but it is said: ``pip install -v`` shows a line starting with
``WARNING: framegraph._speedups was not built``.
"""

import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

# no fused multiply-add: the C loop must give the Python loop's results bit for bit
flags = [] if sys.platform == "win32" else ["-O2", "-ffp-contract=off"]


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
            _warn(exc)


def _warn(exc: BaseException) -> None:
    line = (f"WARNING: framegraph._speedups was not built ({type(exc).__name__}: {exc}); "
            "framegraph will run its pure-Python evaluator (same results, slower). "
            "framegraph.speedups_enabled() returns False.")
    print(line, file=sys.stderr, flush=True)


setup(ext_modules=[Extension("framegraph._speedups", ["framegraph/_speedups.c"],
                             extra_compile_args=flags, optional=True)],
      cmdclass={"build_ext": OptionalBuildExt})
