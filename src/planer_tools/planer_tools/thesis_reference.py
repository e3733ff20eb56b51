"""The thesis' tables, machine-readable, carried as package data and found one way everywhere.

The tables (``planer_tools/data/thesis-tables.json``, transcribed from the thesis) are targets to compare
with and the thesis machine's description (knife run-outs and positions, reference pulse trains); the
code computes every result itself. ``PLANER_REFERENCE_DIR`` points at another directory holding a
``thesis-tables.json`` (for a corrected transcription); nothing outside the installed package is read
otherwise. A missing or malformed file is an error that says where it looked. Where a printed figure does
not follow from the thesis' own parameters (each entry's ``note``): ``docs/thesis-errata.md``.
"""
import copy
import functools
import json
import os
from importlib import resources
from pathlib import Path

__all__ = ["TABLES_FILE", "tables_path", "load_tables", "table", "column"]

TABLES_FILE = "thesis-tables.json"


def tables_path() -> Path:
    """The tables file: ``$PLANER_REFERENCE_DIR/thesis-tables.json`` if set, else the packaged copy."""
    env = os.environ.get("PLANER_REFERENCE_DIR")
    path = Path(env) / TABLES_FILE if env else Path(str(resources.files("planer_tools") / "data" / TABLES_FILE))
    if not path.is_file():
        where = f"PLANER_REFERENCE_DIR={env}" if env else "the planer_tools package data"
        raise FileNotFoundError(f"{TABLES_FILE} not found at {path} ({where})")
    return path


@functools.lru_cache(maxsize=4)
def _load(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable tables file ({exc})") from None


def load_tables() -> dict:
    """The parsed tables (see :func:`tables_path`); one parse per process, a fresh copy per call."""
    return copy.deepcopy(_load(tables_path()))


def table(name: str) -> dict:
    """One table by its key (``"table_8_2_tracking_error_pct"``); a missing key names the known ones."""
    tables = _load(tables_path())
    if name not in tables:
        raise KeyError(f"no table {name!r} in {tables_path()} (known: {', '.join(sorted(tables))})")
    return copy.deepcopy(tables[name])


def column(name: str, col: str, key_col: int = 0) -> dict:
    """``{row[key_col]: row[col]}`` of a table with ``columns``/``rows``; integral numeric keys as int."""
    t = table(name)
    i = t["columns"].index(col)

    def key(v):
        return int(v) if isinstance(v, (int, float)) and float(v).is_integer() else v

    return {key(row[key_col]): row[i] for row in t["rows"]}
