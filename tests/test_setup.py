"""setup.py: a failed compile of the optional C extension is reported, not hidden."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_a_failed_compile_prints_a_warning_and_the_build_still_succeeds(tmp_path):
    env = dict(os.environ, CC="/bin/false")  # a "compiler" that always fails
    proc = subprocess.run(
        [sys.executable, "setup.py", "-q", "build_ext", "--build-lib", str(tmp_path / "lib"),
         "--build-temp", str(tmp_path / "tmp")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "WARNING: framegraph._speedups was not built" in proc.stderr
    assert "WARNING: framegraph._ckernels was not built" in proc.stderr
    assert not list((tmp_path / "lib").rglob("*.so"))


def test_a_working_compiler_builds_the_extension_without_the_warning(tmp_path):
    import shutil

    if shutil.which(os.environ.get("CC", "cc")) is None:
        import pytest

        pytest.skip("no C compiler on this machine")
    proc = subprocess.run(
        [sys.executable, "setup.py", "-q", "build_ext", "--build-lib", str(tmp_path / "lib"),
         "--build-temp", str(tmp_path / "tmp")],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "was not built" not in proc.stderr
    assert list((tmp_path / "lib").rglob("_speedups*.so"))
    assert list((tmp_path / "lib").rglob("_ckernels*.so"))
