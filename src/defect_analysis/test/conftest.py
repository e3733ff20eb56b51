"""Makes plant_sim importable when the tests run from a source checkout (pure Python)."""
import sys
from pathlib import Path

_SRC = Path(__file__).resolve().parents[2]
for pkg in ("plant_sim", "defect_analysis"):
    path = str(_SRC / pkg)
    if path not in sys.path:
        sys.path.insert(0, path)

import pytest  # noqa: E402

from planer_tools.thesis_reference import load_tables  # noqa: E402


@pytest.fixture(scope="session")
def thesis_tables():
    return load_tables()
