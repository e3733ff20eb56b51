"""The thesis tables travel with the project: found as package data, overridable, and nothing reads outside the
clone (the sibling reading folder a developer may have beside it is not there for a user)."""
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from planer_tools import thesis_reference

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]


def test_the_packaged_tables_are_found_from_anywhere(tmp_path):
    """From a directory outside the clone, with no reading folder above it."""
    env = {k: v for k, v in os.environ.items() if k != "PLANER_REFERENCE_DIR"}
    code = ("from planer_tools import thesis_reference as t; p = t.tables_path(); "
            "print(p); print(t.column('table_8_2_tracking_error_pct', 'avg')[3000])")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         check=True).stdout.split("\n")
    path = Path(out[0])
    assert path.name == "thesis-tables.json" and "shared" not in path.parts
    assert path.parent.name == "data" and path.parent.parent.name == "planer_tools"
    assert float(out[1]) == 1.4                  # Table 8.2, 3000 rpm average error %


def test_planer_reference_dir_overrides_and_a_missing_file_names_where(tmp_path, monkeypatch):
    doc = thesis_reference.load_tables()
    doc["table_8_2_tracking_error_pct"]["rows"][0][4] = 9.9
    (tmp_path / "thesis-tables.json").write_text(json.dumps(doc), encoding="utf-8")
    monkeypatch.setenv("PLANER_REFERENCE_DIR", str(tmp_path))
    assert thesis_reference.column("table_8_2_tracking_error_pct", "avg")[2000] == 9.9
    monkeypatch.setenv("PLANER_REFERENCE_DIR", str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match="PLANER_REFERENCE_DIR="):
        thesis_reference.tables_path()


def test_a_missing_table_names_the_known_ones():
    with pytest.raises(KeyError, match="table_8_8_quality"):
        thesis_reference.table("table_9_9")


def test_load_tables_returns_a_copy():
    a = thesis_reference.load_tables()
    a["rig"]["first_mode_hz"] = -1
    assert thesis_reference.load_tables()["rig"]["first_mode_hz"] != -1


def test_nothing_the_project_runs_reads_outside_the_clone():
    """No source, test, tool, benchmark or make file names the sibling reading folder a clone does not have."""
    folder = "sha" + "red"      # spelt in two parts so that this test does not name it itself
    pattern = re.compile(rf"\.\./{folder}|{folder}/reference|{folder}/notes")
    places = [ROOT / "Makefile", ROOT / "env.sh", *[p for d in ("src", "test", "tools", "bench", ".ci")
                                                    for p in (ROOT / d).rglob("*") if p.is_file()]]
    hits = []
    for path in places:
        if "__pycache__" in path.parts or path.suffix in (".png", ".pyc") or path == Path(__file__).resolve():
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue
        hits += [f"{path.relative_to(ROOT)}:{n}" for n, line in enumerate(text.splitlines(), 1)
                 if pattern.search(line)]
    assert not hits, f"these read the sibling {folder} folder, which a clone does not have: {hits}"
