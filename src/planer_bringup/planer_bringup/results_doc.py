"""The JSON inputs of docs/results.md, read so that every error names the file and the key path in it.

``Doc.get`` checks the leaf's type and raises ``ResultsError`` (one line: file, dotted key, what is wrong);
values it returns keep their key path, so a lookup below them names the whole path.  ``fmt`` prints
measured numbers, ``table`` a Markdown table.  Plain Python (stdlib only), as ``results``.
"""
from __future__ import annotations

import json
import pathlib


class ResultsError(ValueError):
    """A malformed input: the file and what is wrong with it, in one line."""


class _Dict(dict):
    """A JSON object that knows its key path in the document (for the error messages)."""

    where: tuple = ()

    def items(self):
        return [(k, _wrap(v, self.where + (k,))) for k, v in super().items()]


class _List(list):
    where: tuple = ()


def _wrap(node, where: tuple):
    if isinstance(node, dict):
        node = _Dict(node)
    elif isinstance(node, list):
        node = _List(_wrap(v, where + (i,)) for i, v in enumerate(node))
    else:
        return node
    node.where = where
    return node


class Doc:
    """One JSON document with the file it came from, so that every error names the file and the key."""

    def __init__(self, path: pathlib.Path, number=None):
        self.path = path
        self.number = number or fmt
        try:
            self.data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ResultsError(f"{path}: not JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ResultsError(f"{path}: cannot be read ({exc})") from None
        if not isinstance(self.data, dict):
            raise ResultsError(f"{path}: expected a JSON object at the top, got {type(self.data).__name__}")

    def get(self, *keys, kind=None, obj=None):
        """``obj[keys[0]][keys[1]]...`` (from the top when ``obj`` is None); ``kind`` checks the leaf."""
        base = () if obj is None else getattr(obj, "where", ())
        node = self.data if obj is None else obj
        for i, key in enumerate(keys):
            if isinstance(node, dict) and key in node:
                node = node[key]
            elif isinstance(node, list) and isinstance(key, int) and -len(node) <= key < len(node):
                node = node[key]
            else:
                raise ResultsError(f"{self.path}: missing {_dotted(base + keys[:i + 1])}")
        if kind == "number" and (isinstance(node, bool) or not isinstance(node, (int, float))):
            raise ResultsError(f"{self.path}: {_dotted(base + keys)} should be a number, got {node!r}")
        if kind is not None and kind != "number" and not isinstance(node, kind):
            raise ResultsError(f"{self.path}: {_dotted(base + keys)} should be {kind.__name__}, got {node!r}")
        return _wrap(node, base + keys)

    def num(self, *keys, obj=None) -> str:
        return self.number(self.get(*keys, kind="number", obj=obj))

    def opt(self, *keys, obj=None) -> str:
        """As ``num``, but a missing key, null or NaN reads "-" (figures a run may not have)."""
        node = self.data if obj is None else obj
        for key in keys:
            if not isinstance(node, dict) or node.get(key) is None:
                return "-"
            node = node[key]
        if isinstance(node, float) and node != node:
            return "-"
        return self.num(*keys, obj=obj)


def _dotted(keys: tuple) -> str:
    return ".".join(str(k) for k in keys)


def fmt(x) -> str:
    """A measured number as it reads best: integers as they are, floats to 4 significant digits."""
    if isinstance(x, bool) or not isinstance(x, float):
        return str(x)
    return f"{x:.0f}" if abs(x) >= 1000 else f"{x:.4g}"


def table(header: list[str], rows: list[list]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
