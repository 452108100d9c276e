"""CLI argument and calibration-file errors: one line, non-zero exit, nothing applied."""

import subprocess
import sys
from pathlib import Path

import pytest

from framegraph.cli import _read_calibration, main
from framegraph.errors import InvalidInputError
from framegraph.store import SQLiteStore

REPO = Path(__file__).resolve().parents[1]


def test_watch_rate_must_be_positive():
    proc = subprocess.run([sys.executable, "-m", "framegraph", "lookup", "A", "E", "--watch",
                           "--rate", "0"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "must be a finite number > 0" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_frame_kind_contradicting_its_transforms_is_refused(tmp_path):
    f = tmp_path / "cal.yaml"
    f.write_text("frames:\n  - {name: cam, kind: image}\n"
                 "transforms:\n  - {parent: table, child: cam, translation: [0, 0, 1],\n"
                 "     rotation: {rpy: [0, 0, 0]}}\n")
    with pytest.raises(InvalidInputError, match=r"frames\[0\] declares 'cam' image"):
        _read_calibration(str(f))


def test_refused_file_leaves_the_store_untouched(tmp_path, capsys):
    f = tmp_path / "cal.json"
    f.write_text('{"frames": [{"name": "newf"}], "transforms": ['
                 '{"parent": "a", "child": "b", "translation": [0, 0, 0], '
                 '"rotation": {"rpy": [0, 0, 0]}}, '
                 '{"parent": "a", "child": "c", "matrix": [[1, 0, 0, 0], [0, 1, 0, 0], '
                 '[0, 0, -1, 0], [0, 0, 0, 1]], "kind": "rigid"}]}')
    store = tmp_path / "s.db"
    assert main(["load", str(f), "--store", str(store)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "transforms[1]" in err[0]
    s = SQLiteStore(str(store))
    try:
        assert s.load() == []
    finally:
        s.close()
