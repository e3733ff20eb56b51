"""Command-line conventions shared by the project's commands: bad invocation is one line on stderr, exit 2."""
import argparse
import sys

EXIT_USAGE = 2


class OneLineArgumentParser(argparse.ArgumentParser):
    """argparse that reports errors as a single line (what, and the usage hint) and exits 2."""

    def error(self, message):  # argparse's hook for every parse error
        print(f"{self.prog}: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(EXIT_USAGE)


def fail(prog: str, message: str) -> int:
    print(f"{prog}: {message}", file=sys.stderr)
    return EXIT_USAGE


def png_path_problem(flag: str, path: str) -> str | None:
    """Why ``path`` cannot take a PNG plot (checked before any work), or None.  Shared by every command
    with --png so that a bad path is refused at once in the same words, not after a long run."""
    if not path.lower().endswith(".png"):
        return f"{flag} {path}: expected a file name ending in .png"
    return output_path_problem(flag, path, "a file name ending in .png")


def output_path_problem(flag: str, path: str, expected: str = "a file name") -> str | None:
    """Why ``path`` cannot be written (a directory, a missing or read-only folder), or None; checked
    before any work and without creating the file."""
    import os
    if os.path.isdir(path):
        return f"{flag} {path}: is a directory; expected {expected}"
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        return f"{flag} {path}: directory {parent} does not exist"
    if not os.access(parent, os.W_OK) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        return f"{flag} {path}: {'file' if os.path.exists(path) else 'directory ' + parent} is not writable"
    return None


def output_dir_problem(label: str, path: str) -> str | None:
    """Why directory ``path`` cannot be made or written into (its nearest existing ancestor is a file or is
    read-only), or None; checked before any work and without creating anything."""
    import os
    there = os.path.abspath(path)
    while not os.path.exists(there):
        there = os.path.dirname(there)
    if not os.path.isdir(there):
        return f"{label} {path}: {there} is a file; expected a directory (created if missing)"
    if not os.access(there, os.W_OK):
        return f"{label} {path}: directory {there} is not writable"
    return None


def finite_seconds_problem(flag: str, value: float, most_s: float = 86400.0) -> str | None:
    """Why a duration flag is unusable (NaN, infinite, <= 0 or absurdly long would hang), or None."""
    if not (0.0 < value <= most_s):       # also false for NaN
        return f"{flag} {value:g}: expected 0 < seconds <= {most_s:g}"
    return None


def quiet_on_closed_pipe() -> None:
    """End quietly when stdout's reader goes away (``planer-echo ... | head``), as Unix tools do,
    instead of a BrokenPipeError traceback."""
    import signal
    if hasattr(signal, "SIGPIPE"):
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)


def python_only_stdout() -> None:
    """Keep this process's stdout for what Python prints (a command's JSON) and send what C libraries write on
    file descriptor 1 to stderr: Fast DDS logs its errors on stdout, and one such line in the middle of
    ``--json`` output breaks every reader of it. For the rest of the process; nothing when stdout is not the
    process's own (a caller captures it) or this was done already."""
    import os
    if sys.stdout is not sys.__stdout__ or sys.__stdout__ is None:
        return
    sys.stdout.flush()
    real = os.dup(1)
    os.dup2(2, 1)
    sys.stdout = open(real, "w", buffering=1, closefd=True)     # (no longer sys.__stdout__: done once)
