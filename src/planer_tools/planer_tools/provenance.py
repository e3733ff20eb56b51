"""Where a measured figure comes from: the commit, the date, the host's cores and the command.

Every JSON that `make demo`, `make bench` and `make soak` write carries this block under ``provenance``;
`make results` renders it beside the figures and refuses a JSON whose commit is older than the last change
to the files it measures (``planer_bringup.results``). Plain Python (git through subprocess), no rclpy.
"""
from __future__ import annotations

import datetime as dt
import os
import shlex
import subprocess
import sys

# What a measurement depends on, as git pathspecs: the code (not its tests) and the benchmarks.
MEASURED_PATHS = ("src", "bench", ":(exclude)src/*/test/*")


def _git(*args: str, cwd: str | None = None) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def provenance(command: str | None = None, cwd: str | None = None) -> dict:
    """The provenance block of a result written now.

    Parameters
    ----------
    command : str, optional
        The command a user types to reproduce the result (default: this process's command line).
    cwd : str, optional
        A directory inside the checkout (default: the current directory).

    Returns
    -------
    dict
        ``commit`` (full hash, or None outside a git checkout), ``dirty`` (uncommitted changes to the measured
        files), ``date_utc`` (ISO 8601), ``host_cores`` (``os.cpu_count()``) and ``command``.
    """
    commit = _git("rev-parse", "HEAD", cwd=cwd)
    status = _git("status", "--porcelain", "--untracked-files=no", "--", *MEASURED_PATHS, cwd=cwd)
    return {"commit": commit, "dirty": bool(status) if commit else None,
            "date_utc": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "host_cores": os.cpu_count(),
            "command": command or _own_command()}


def _own_command() -> str:
    """This process's command line as a user would type it (``python bench/x.py ...`` for a script)."""
    argv0 = sys.argv[0]
    head = ["python", os.path.relpath(argv0)] if argv0.endswith(".py") else [os.path.basename(argv0)]
    return shlex.join([*head, *sys.argv[1:]])
