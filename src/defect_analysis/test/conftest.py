"""Makes plant_sim importable when the tests run from a source checkout (pure Python)."""
import sys
from pathlib import Path

_SRC = Path(__file__).resolve().parents[2]
for pkg in ("plant_sim", "defect_analysis"):
    path = str(_SRC / pkg)
    if path not in sys.path:
        sys.path.insert(0, path)

import json  # noqa: E402

import pytest  # noqa: E402

_TABLES = _SRC.parents[1] / "shared" / "reference" / "thesis-tables.json"
if not _TABLES.exists():
    _TABLES = _SRC.parents[1].parent / "shared" / "reference" / "thesis-tables.json"


@pytest.fixture(scope="session")
def thesis_tables():
    if not _TABLES.exists():
        pytest.skip(f"{_TABLES} not present")
    return json.loads(_TABLES.read_text())
