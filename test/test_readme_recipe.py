"""The README's closed-loop recipe ("Running one node"), run line by line as written, one process per command.

Lines ending in ``&`` start a node in the background; ``kill %1 %2 ...`` sends those jobs SIGTERM;
``source env.sh`` is what the test environment already is; every other line runs in bash as a user
would type it.  The block is read from README.md, so the test and the document cannot drift apart.
"""
import pathlib
import re
import shlex
import signal
import subprocess
import time
import pytest

pytestmark = pytest.mark.graph

ROOT = pathlib.Path(__file__).resolve().parents[1]
MARKER = "Closed loop with every parameter at its default"


def recipe_lines() -> list[str]:
    text = (ROOT / "README.md").read_text()
    start = text.index(MARKER)
    block = re.search(r"```\n(.*?)```", text[start:], re.S)
    assert block, f"no code block after '{MARKER}' in README.md"
    return [line.strip() for line in block.group(1).splitlines() if line.strip()]


def test_the_readme_recipe_parses_into_the_steps_it_promises():
    lines = recipe_lines()
    words = [shlex.split(line, comments=True) for line in lines]
    assert [w[0] for w in words if w[-1] == "&"] == ["spindle_plant", "lqg_controller", "runout_reference"]
    assert all(len(w) == 2 for w in words if w[-1] == "&"), "the recipe starts every node with its defaults"
    assert any(w[0] == "planer-identify" for w in words) and words[-1][0] == "kill"


def test_the_readme_closed_loop_recipe_identifies_tracks_and_stops_cleanly(ros_env):
    """Slow (~30-60 s): three node processes started as a user would, a whole Identify over DDS (the default
    10 s sweep in lock-step) and the tracking that follows, then every node stopped with SIGTERM."""
    jobs, outputs = [], {}
    try:
        for line in recipe_lines():
            argv = shlex.split(line, comments=True)
            if not argv or argv[0] == "source":
                continue
            if argv[-1] == "&":
                jobs.append((argv[0], subprocess.Popen(argv[:-1], env=ros_env, cwd=ROOT, stdout=subprocess.PIPE,
                                                       stderr=subprocess.STDOUT, text=True)))
                continue
            if argv[0] == "kill":
                stopped = {}
                for spec in argv[1:]:
                    name, proc = jobs[int(spec.lstrip("%")) - 1]
                    sent = time.monotonic()
                    proc.send_signal(signal.SIGTERM)
                    code = proc.wait(timeout=10)
                    stopped[name] = (code, time.monotonic() - sent, proc.stdout.read())
                for name, (code, took_s, log) in stopped.items():
                    assert code == 0, f"{name} exit {code} after SIGTERM:\n{log}"
                    assert took_s < 1.0, f"{name} took {took_s:.2f} s to stop"
                    for bad in ("Traceback", "[FATAL]", "Error occurred"):
                        assert bad not in log, f"{name} printed {bad!r}:\n{log}"
                continue
            out = subprocess.run(line, shell=True, executable="/bin/bash", env=ros_env, cwd=ROOT,
                                 capture_output=True, text=True, timeout=180)
            assert out.returncode == 0, f"{line!r}: exit {out.returncode}\n{out.stdout}{out.stderr}"
            outputs[argv[0]] = out.stdout
    finally:
        for _, proc in jobs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert "success: True" in outputs["planer-identify"], outputs["planer-identify"]
    status = dict(line.split(": ", 1) for line in outputs["planer-echo"].splitlines()
                  if ": " in line and not line.startswith(" "))
    assert status["mode"] == "2 (tracking)", outputs["planer-echo"]
    assert status["reference_revision"] == "1" and status["watchdog_trips"] == "0", outputs["planer-echo"]
    # One status snapshot: the rms of the last revolution (20 samples at 3000 rpm against the 12 um trapezoidal
    # pulses), which scatters 1.43-1.52 um between snapshots of a loop that tracks (test_minimal_drivers
    # measured it); open loop the reference alone is 5.3 um rms.  The bar the other graph tests hold a tracking
    # loop's snapshot to; eq. 8.2 at the knives is judged by the scenarios.
    assert float(status["rms_tracking_error_um"]) < 2.0, outputs["planer-echo"]
