"""planer-machine's progress on stderr (planer_tools.progress): one updating line per phase on a terminal,
one summary line per phase when piped.  One `tracking --rpm 3000` run per test (identification, then
settle and measure for the controller and for the thesis-structure LQG: five phases)."""
import fcntl
import os
import pty
import re
import select
import struct
import subprocess
import sys
import termios
import tty

import pytest

pytestmark = pytest.mark.scenario

CMD = [sys.executable, "-m", "planer_bringup.machine_cli", "tracking", "--rpm", "3000"]
PHASES = ["identification", "tracking 3000 rpm settle", "tracking 3000 rpm measure",
          "tracking 3000 rpm, thesis-structure LQG settle", "tracking 3000 rpm, thesis-structure LQG measure"]
PERCENT_LINE = re.compile(r"\d+ ?%$")          # the old "identification: 19 %" lines


def _env():
    env = dict(os.environ)
    env.pop("PLANER_PROGRESS", None)            # the terminal test decides
    return env


def test_on_a_terminal_each_phase_is_one_line_updated_in_place():
    master, slave = pty.openpty()
    tty.setraw(slave)                           # no "\n" -> "\r\n": the carriage returns seen are the program's
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    proc = subprocess.Popen(CMD, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave, env=_env())
    os.close(slave)
    raw = b""
    try:
        while True:
            ready, _, _ = select.select([master], [], [], 0.5)
            if ready:
                try:
                    chunk = os.read(master, 65536)
                except OSError:                 # EIO: the child closed its end
                    break
                if not chunk:
                    break
                raw += chunk
            elif proc.poll() is not None:
                break
        stdout = proc.stdout.read().decode()
        assert proc.wait(timeout=120) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stdout.close()
        os.close(master)
    err = raw.decode()
    assert "tracking 3000 rpm (rig): average error" in stdout
    assert err.count("\r") > 2 * len(PHASES), err               # updates in place
    final = [line.split("\r")[-1] for line in err.split("\n")]
    assert final[-1] == ""                                       # ends with its last phase's line
    final = final[:-1]
    assert len(final) == len(PHASES), final                      # one final line per phase, nothing else
    for line, label in zip(final, PHASES):
        assert line.startswith(f"{label}: 100%"), line


def test_piped_each_phase_is_one_summary_line():
    proc = subprocess.run(CMD, capture_output=True, text=True, env=_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    assert "\r" not in proc.stderr
    assert not [line for line in lines if PERCENT_LINE.search(line)], lines
    assert len(lines) == len(PHASES), lines
    for line, label in zip(lines, PHASES):
        assert re.fullmatch(rf"{label}: \d+ periods in \d+\.\d s", line), line
