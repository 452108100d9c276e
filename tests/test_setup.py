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


def test_the_build_installs_the_service_as_framegraph_service_with_its_static_files(tmp_path):
    """What a wheel (and the Docker image's ``pip install .``) gets from pyproject's
    ``package-dir``: ``framegraph_service`` from the api/ folder, its static files, no
    top-level ``api``."""
    proc = subprocess.run([sys.executable, "setup.py", "-q", "build_py", "--build-lib",
                           str(tmp_path)], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    top = sorted(p.name for p in tmp_path.iterdir())
    assert "framegraph_service" in top and "framegraph" in top and "api" not in top, top
    service = tmp_path / "framegraph_service"
    for rel in ("app.py", "routers/uploads.py", "stream/hub.py", "static/ui/index.html"):
        assert (service / rel).is_file(), rel
    vendored = {p.relative_to(ROOT / "api") for p in (ROOT / "api" / "static").rglob("*")
                if p.is_file()}
    built = {p.relative_to(service) for p in (service / "static").rglob("*") if p.is_file()}
    assert vendored <= built, sorted(map(str, vendored - built))[:5]
