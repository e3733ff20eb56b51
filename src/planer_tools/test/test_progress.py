"""planer_tools.progress: a live bar on a terminal, one summary line per phase otherwise, nothing when quiet."""
import io
import re
import threading

import pytest

from planer_tools import progress

pytestmark = pytest.mark.unit


class _Tty(io.StringIO):
    def isatty(self):
        return True


def _run(mode, total=2500, stream=None, label="tracking 3000 rpm settle"):
    stream = io.StringIO() if stream is None else stream
    with progress.phase(label, total, stream=stream, mode_override=mode) as bar:
        for _ in range(25):
            bar.update(100)
    return stream.getvalue()


def test_the_mode_follows_isatty_unless_overridden(monkeypatch):
    monkeypatch.delenv(progress.ENV, raising=False)
    assert progress.mode(True, _Tty()) == "bar"
    assert progress.mode(True, io.StringIO()) == "summary"
    assert progress.mode(False, _Tty()) == "off"
    monkeypatch.setenv(progress.ENV, "summary")
    assert progress.mode(True, _Tty()) == "summary"
    assert progress.mode(True, _Tty(), override="bar") == "bar"
    assert progress.mode(False, io.StringIO(), override="bar") == "off"      # --quiet wins
    monkeypatch.setenv(progress.ENV, "sometimes")
    with pytest.raises(ValueError, match=progress.ENV):
        progress.mode(True, io.StringIO())


def test_not_a_terminal_one_summary_line_per_phase():
    out = _run("summary")
    assert re.fullmatch(r"tracking 3000 rpm settle: 2500 periods in \d+\.\d s\n", out), out
    s = io.StringIO()
    with progress.phase("cutting 1000 rpm uncompensated, camera measurement", stream=s, mode_override="summary"):
        pass
    assert re.fullmatch(r"cutting 1000 rpm uncompensated, camera measurement in \d+\.\d s\n", s.getvalue())


def test_a_terminal_gets_one_line_updated_in_place():
    out = _run("bar", stream=_Tty())
    assert out.count("\r") > 1 and out.count("\n") == 1 and out.endswith("\n")
    final = out.split("\n")[0].split("\r")[-1]
    assert final.startswith("tracking 3000 rpm settle: 100%") and "2500/2500" in final


def test_quiet_writes_nothing_and_no_thread_is_left():
    before = set(threading.enumerate())
    assert _run("off", stream=_Tty()) == ""
    _run("bar", stream=_Tty())
    assert [t for t in threading.enumerate() if t not in before and t.is_alive()] == []


def test_a_phase_that_stops_early_ends_at_its_count_and_one_that_fails_has_no_summary():
    s = io.StringIO()
    with progress.phase("cut", 1000, stream=s, mode_override="summary") as bar:
        bar.set(812)
        bar.postfix("x")
    assert re.fullmatch(r"cut: 812 periods in \d+\.\d s \(x\)\n", s.getvalue())
    t = _Tty()
    with progress.phase("cut", 1000, stream=t, mode_override="bar") as bar:
        bar.set(812)
    assert "812/812" in t.getvalue().split("\r")[-1]
    s = io.StringIO()
    with pytest.raises(RuntimeError):
        with progress.phase("cut", 1000, stream=s, mode_override="summary") as bar:
            raise RuntimeError("the surface recorder returned no profile")
    assert s.getvalue() == ""


def test_say_writes_a_line_above_a_live_bar_and_nothing_when_quiet():
    t = _Tty()
    with progress.phase("settle", 100, stream=t, mode_override="bar") as bar:
        bar.update(50)
        progress.say("pass 1: residual 0.2 um", stream=t)
        progress.say("not this", enabled=False, stream=t)
    lines = [line.split("\r")[-1] for line in t.getvalue().split("\n")]
    assert "pass 1: residual 0.2 um" in lines and "not this" not in t.getvalue()
    assert lines[-2].startswith("settle: 100%")
    s = io.StringIO()
    progress.say("pass 1: residual 0.2 um", stream=s)
    assert s.getvalue() == "pass 1: residual 0.2 um\n"


def test_json_stays_alone_on_stdout_while_c_libraries_write_on_descriptor_1():
    """Fast DDS logs its errors on fd 1: after python_only_stdout they land on stderr, Python's prints on
    stdout, so ``planer-machine ... --json | jq`` reads one JSON document."""
    import subprocess
    import sys
    code = ("import os; from planer_tools.cli import python_only_stdout; python_only_stdout(); "
            "python_only_stdout(); os.write(1, b'C-LEVEL NOISE\\n'); print('{\"a\": 1}')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout == '{"a": 1}\n' and out.stderr == "C-LEVEL NOISE\n"
