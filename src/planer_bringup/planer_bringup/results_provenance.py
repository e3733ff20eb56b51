"""Provenance and staleness of the figures in docs/results.md.

Each section is headed by the provenance its JSON recorded (``planer_tools.provenance``).  Figures are stale
when the last commit that changed the code they measure (``MEASURED_PATHS``) is not their commit or one of its
ancestors; git is asked through subprocess, and a checkout whose history cannot be read counts as stale.
``provenance_line`` writes the line ``recorded_commit`` reads back from a kept section.  Plain Python
(stdlib only), as ``results``.
"""
from __future__ import annotations

import pathlib
import re
import subprocess

# What each JSON measures, as git pathspecs (planer_tools.provenance.MEASURED_PATHS, which this module, plain
# Python on no PYTHONPATH but its own package, cannot import).
MEASURED_PATHS = ("src", "bench", ":(exclude)src/*/test/*")
_COMMIT_IN_LINE = re.compile(r"^From `[^`]*` \(commit ([0-9a-f]{7,40})")


def _git(repo: pathlib.Path, *args: str) -> subprocess.CompletedProcess | None:
    try:
        return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None


def staleness(commit: str | None, repo: pathlib.Path) -> str | None:
    """Why figures measured at ``commit`` are stale in the checkout ``repo``, or None when they are current.

    Current means: the last commit that changed the measured files (``MEASURED_PATHS``) is ``commit`` or one
    of its ancestors.
    """
    if not commit:
        return "it records no commit"
    last = _git(repo, "log", "-1", "--format=%H", "--", *MEASURED_PATHS)
    if last is None or last.returncode != 0 or not last.stdout.strip():
        return f"the history of {repo} cannot be read (not a git checkout?)"
    last_commit = last.stdout.strip()
    known = _git(repo, "cat-file", "-e", f"{commit}^{{commit}}")
    if known is None or known.returncode != 0:
        return f"its commit {commit[:10]} is not in this checkout"
    ancestor = _git(repo, "merge-base", "--is-ancestor", last_commit, commit)
    if ancestor is not None and ancestor.returncode == 0:
        return None
    return f"its commit {commit[:10]} is older than {last_commit[:10]}, the last change to the code it measures"


def provenance_line(path: pathlib.Path, prov) -> str:
    """The line under a section's heading: the file it came from and the provenance that file recorded."""
    if not isinstance(prov, dict):
        return f"From `{path}` (no provenance recorded)."
    commit = prov.get("commit") or "unknown"
    dirty = " with uncommitted changes" if prov.get("dirty") else ""
    return (f"From `{path}` (commit {commit[:10]}{dirty}, {prov.get('date_utc', 'date unknown')}, "
            f"{prov.get('host_cores', '?')} cores, `{prov.get('command', '?')}`).")


def recorded_commit(line: str) -> str | None:
    """The commit a ``provenance_line`` names, or None (no provenance, or not such a line)."""
    match = _COMMIT_IN_LINE.match(line)
    return match.group(1) if match else None
