"""Where the thesis' machine-readable tables live, found one way for every test and benchmark.

The tables are targets to compare with, never inputs to the code.  They sit in
``shared/reference/thesis-tables.json`` beside the clone (``../shared``); ``PLANER_REFERENCE_DIR``
points elsewhere.  A missing file is an error that says where it looked, not a silent skip.
"""
import json
import os
from pathlib import Path

__all__ = ["tables_path", "load_tables"]

_RELATIVE = Path("shared") / "reference" / "thesis-tables.json"


def tables_path(start: str | os.PathLike | None = None) -> Path:
    """The tables file: $PLANER_REFERENCE_DIR, else ``shared/reference`` above ``start`` or the cwd."""
    env = os.environ.get("PLANER_REFERENCE_DIR")
    candidates = [Path(env) / "thesis-tables.json"] if env else []
    for origin in (Path(start).resolve() if start else None, Path.cwd().resolve()):
        if origin is not None:
            candidates += [parent / _RELATIVE for parent in (origin, *origin.parents)]
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(f"{_RELATIVE} not found above {start or Path.cwd()} "
                            "(expected ../shared beside the clone, or set PLANER_REFERENCE_DIR)")


def load_tables(start: str | os.PathLike | None = None) -> dict:
    """The parsed tables (see :func:`tables_path`)."""
    return json.loads(tables_path(start).read_text(encoding="utf-8"))
