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
