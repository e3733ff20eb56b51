"""IdentificationJob (the Identify action's work, no ROS): phases and progress, result, cancel, stall, refusals."""
import math
import time

import numpy as np
import pytest

from planer_tools import thesis_reference
from spindle_control.controller import ControllerConfig, Mode, Sample, SpindleController
from spindle_control.identification_job import STALL_S, IdentificationJob, Phase
from spindle_control.knowledge_base import KnowledgeBase
from spindle_control.plant_model import StateSpaceModel

pytestmark = pytest.mark.scenario   # closed-loop identifications, no DDS

TS = 1e-3
RPM = 1000.0


def appendix_b_model():
    t = thesis_reference.table("appendix_b_model")
    return StateSpaceModel(t["A"], t["B"], t["C"], t["F"], t["Ts_s"], source="Appendix B")


class Loop:
    """The Appendix B plant closed over a SpindleController through the job, as the node does per sample."""

    def __init__(self, threaded=False):
        self.ctl = SpindleController(ControllerConfig())
        self.stored, self.outcomes, self.feedback = [], [], []
        self.job = IdentificationJob(self.stored.append, cutterhead_mass_g=190.0)
        m = appendix_b_model()
        self.a, self.b, self.c = (np.asarray(v, dtype=float) for v in (m.a, m.b, m.c))
        self.x = np.zeros(self.a.shape[0])
        self.k, self.u, self.threaded, self.volts = 0, 0.0, threaded, []

    def request(self, refusal=None, **sweep):
        return self.job.request(self.outcomes.append, lambda *f: self.feedback.append(f), refusal, **sweep)

    def step(self):
        y = float(np.ravel(self.c @ self.x)[0])
        count = int(self.k * 2000 * RPM / 60 * TS) % 2000
        s = Sample(self.k, count, True, y / math.sqrt(2), y / math.sqrt(2), RPM, self.k * TS)
        self.job.before_sample(self.ctl, TS)
        cmd = self.ctl.update(s)
        self.u = 0.5 * (cmd.voltage_d_v - cmd.voltage_b_v)
        self.volts.append(self.u)
        self.job.after_sample(self.ctl, RPM, self.threaded)
        self.x = self.a @ self.x + self.b.ravel() * self.u
        self.k += 1

    def run_until(self, done, limit=20000):
        while not done() and limit:
            self.step()
            limit -= 1
            if self.job.fitting:
                time.sleep(1e-3)       # the worker fits while the samples are answered (real time)
        assert done(), "the loop did not get there"


@pytest.mark.parametrize("threaded", [False, True])
def test_an_identification_reports_its_phases_and_ends_with_the_model(threaded):
    loop = Loop(threaded)
    assert loop.request(duration_s=2.0)
    assert loop.job.busy and loop.job.phase is Phase.WAITING
    loop.run_until(lambda: loop.outcomes)
    out = loop.outcomes[0]
    assert out.success and out.model_order in (2, 4, 6) and out.fit_pct > 90.0, out
    assert out.message.startswith(f"order {out.model_order}, fit ")
    phases = [f[0] for f in loop.feedback]
    assert [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p] == \
        [Phase.WAITING, Phase.SWEEP, Phase.FIT, Phase.RETUNE]
    sweep = [(progress, n) for phase, progress, n in loop.feedback if phase is Phase.SWEEP]
    assert len(sweep) == 2000 // 100 and sweep == sorted(sweep) and sweep[-1] == (0.95, 1900)
    assert [f[1:] for f in loop.feedback if f[0] is Phase.FIT] == [(1.0, 2000)]      # the whole sweep recorded
    assert loop.ctl.mode is Mode.TRACKING and loop.ctl.gains is not None
    assert len(loop.stored) == 1 and loop.stored[0].cutterhead_mass_g == 190.0 and loop.stored[0].rpm == RPM
    assert not loop.job.busy and loop.job.state() == "none"


def test_cancel_stops_the_sweep_at_once_and_holds_zero_volts():
    loop = Loop()
    loop.request()
    loop.run_until(lambda: loop.ctl.mode is Mode.IDENTIFYING and max(map(abs, loop.volts[-50:])) > 5.0)
    assert loop.job.cancel(loop.ctl)
    assert len(loop.outcomes) == 1 and loop.outcomes[0].canceled and not loop.outcomes[0].success
    assert "0 V held" in loop.outcomes[0].message
    n = len(loop.volts)
    for _ in range(500):
        loop.step()
    assert loop.volts[n:] == [0.0] * 500 and loop.ctl.mode is Mode.IDLE
    assert not loop.job.cancel(loop.ctl) and loop.stored == []


def test_cancel_of_a_re_identification_holds_zero_volts_not_the_old_gains():
    loop = Loop()
    loop.ctl.set_model(appendix_b_model())
    loop.request()
    loop.run_until(lambda: loop.ctl.mode is Mode.IDENTIFYING and len(loop.volts) > 100)
    loop.job.cancel(loop.ctl)
    n = len(loop.volts)
    for _ in range(300):
        loop.step()
    assert loop.volts[n:] == [0.0] * 300 and loop.ctl.mode is Mode.IDLE


def test_refused_requests_end_at_once_with_the_reason():
    loop = Loop()
    assert not loop.request(refusal="identification refused: lqg_controller is inactive")
    assert loop.outcomes[-1].message == "identification refused: lqg_controller is inactive"
    assert loop.request()
    assert not loop.request()
    assert loop.outcomes[-1].message.startswith("identification refused: one is already running")
    loop.job.end("identification not finished: lqg_controller is shutting down")
    assert [o.success for o in loop.outcomes] == [False, False, False] and not loop.job.busy
    bad = Loop()
    bad.request(duration_s=0.5)                 # the sweep's own check: 1..60 s
    bad.step()
    assert "bad sweep" in bad.outcomes[0].message and "duration_s" in bad.outcomes[0].message


def test_no_samples_end_the_job_naming_the_stall(monkeypatch):
    loop = Loop()
    now = [1000.0]
    monkeypatch.setattr(time, "monotonic", lambda: now[0])
    loop.request()
    loop.job.watch(0)
    now[0] += STALL_S + 0.1
    loop.job.watch(0)
    assert loop.outcomes[0].message == \
        f"identification not started: no sample for {STALL_S:g} s (is the plant running?)"
    loop.request()
    loop.run_until(lambda: loop.ctl.mode is Mode.IDENTIFYING)
    loop.job.watch(loop.k)
    now[0] += STALL_S + 0.1
    loop.job.watch(loop.k)
    assert loop.outcomes[1].message == f"identification aborted: no sample for {STALL_S:g} s"
    loop.step()                                  # the next sample ends the sweep
    assert loop.ctl.mode is not Mode.IDENTIFYING


def test_a_sensor_dropout_mid_sweep_ends_the_job_with_the_reason_and_stores_nothing():
    loop = Loop()
    loop.request()
    loop.run_until(lambda: loop.job.phase is Phase.SWEEP and loop.ctl.sweep.recorded > 200)
    s = Sample(loop.k, 0, True, math.nan, math.nan, RPM, loop.k * TS)      # both probes lost
    loop.job.before_sample(loop.ctl, TS)
    loop.ctl.update(s)
    loop.job.after_sample(loop.ctl, RPM, threaded=False)
    assert len(loop.outcomes) == 1 and not loop.outcomes[0].success
    assert loop.outcomes[0].message == "identification aborted: sensor dropout during the sweep"
    assert loop.ctl.mode is not Mode.IDENTIFYING and not loop.job.busy and loop.stored == []


def test_a_failing_fit_in_the_worker_is_reported_and_the_samples_are_answered_with_0_v_meanwhile():
    loop = Loop(threaded=True)
    loop.c = np.zeros_like(loop.c)            # the probes see nothing: no response recorded
    loop.request(duration_s=1.0)
    loop.run_until(lambda: loop.job.phase is Phase.FIT)
    n = len(loop.volts)
    loop.run_until(lambda: loop.outcomes)
    out = loop.outcomes[0]
    assert not out.success and out.model_order == 0
    assert out.message == "identify: no excitation or no response recorded (is the actuator connected?)"
    assert loop.volts[n:] == [0.0] * (len(loop.volts) - n)          # the fit ran while 0 V was answered
    assert loop.ctl.mode is Mode.IDLE and loop.stored == [] and not loop.job.fitting
    assert loop.ctl.identification_message == f"identification failed: {out.message}"


def test_configure_installs_the_stored_gains_and_a_new_identification_rewrites_the_file(tmp_path):
    path = str(tmp_path / "gains.yaml")
    first = Loop()
    first.job = IdentificationJob()
    assert first.job.configure(first.ctl, path, 190.0, RPM) is None and first.ctl.gains is None
    first.request(duration_s=2.0)
    first.run_until(lambda: first.outcomes)
    assert first.outcomes[0].success, first.outcomes[0]
    stored = KnowledgeBase.load(path).lookup(190.0, RPM)
    assert stored is not None and stored.model_order == first.outcomes[0].model_order
    again = SpindleController(ControllerConfig())
    job = IdentificationJob()
    entry = job.configure(again, path, 190.0, RPM)
    assert entry is not None and again.mode is Mode.TRACKING and again.gains is not None
    assert job.configure(SpindleController(ControllerConfig()), path, 106.0, RPM) is None   # another cutterhead


def test_a_knowledge_base_that_cannot_be_written_fails_the_re_tune_with_the_reason(tmp_path):
    loop = Loop()
    loop.job = IdentificationJob()
    (tmp_path / "not_a_dir").write_text("a file where the base's directory should be")
    loop.job.configure(loop.ctl, str(tmp_path / "not_a_dir" / "gains.yaml"), 190.0, RPM)
    loop.request(duration_s=2.0)
    loop.run_until(lambda: loop.outcomes)
    out = loop.outcomes[0]
    assert not out.success and out.message.startswith("identification re-tune failed: "), out
    assert "not_a_dir" in out.message and loop.ctl.mode is Mode.TRACKING    # the model is in use, unsaved
    unconfigured = Loop()
    unconfigured.job = IdentificationJob()
    unconfigured.request(duration_s=2.0)
    unconfigured.run_until(lambda: unconfigured.outcomes)
    assert unconfigured.outcomes[0].message == ("identification re-tune failed: no knowledge base to store the "
                                                "entry in (configure the job first)")


def _answers(ctl, n=400):
    """The controller's answers to ``n`` samples of a fixed probe signal (no plant: a deterministic input)."""
    out = []
    for k in range(n):
        y = 2.0 * math.sin(0.3 * k)
        count = int(k * 2000 * RPM / 60 * TS) % 2000
        out.append(ctl.update(Sample(k, count, True, y / math.sqrt(2), y / math.sqrt(2), RPM, k * TS)).voltage_d_v)
    return np.array(out)


def test_a_design_prepared_off_the_loop_answers_as_the_one_made_between_samples():
    m = appendix_b_model()
    in_loop = SpindleController(ControllerConfig(horizon_samples=50))
    in_loop.set_model(m)
    in_loop.prepare_speed(RPM)
    prepared = SpindleController(ControllerConfig(horizon_samples=50))
    law, revision = prepared.law, prepared.model_revision
    prep = prepared.prepare_model(m, None, RPM)
    assert prepared.law is law and prepared.model_revision == revision and prepared.gains is None  # untouched
    prepared.install_prepared(prep)
    assert prepared.law is prep.law and prepared.model_revision == revision + 1 and prepared.mode is Mode.TRACKING
    np.testing.assert_allclose(_answers(prepared), _answers(in_loop), rtol=1e-9, atol=1e-12)


def test_a_prepared_design_is_redone_if_the_configuration_changed_meanwhile():
    ctl = SpindleController(ControllerConfig())
    prep = ctl.prepare_model(appendix_b_model(), None, RPM)
    ctl.apply_live_change(ctl.prepare_live_change(learning_gain=0.1))
    ctl.install_prepared(prep)
    assert ctl.law is not prep.law and ctl.law.config.learning_gain == 0.1 and ctl.mode is Mode.TRACKING


def test_the_worker_designs_the_gains_so_that_installing_them_is_cheap(monkeypatch):
    loop = Loop(threaded=True)
    in_loop = []
    real = SpindleController.set_model
    monkeypatch.setattr(SpindleController, "set_model", lambda self, *a, **k: (in_loop.append(1), real(self, *a, **k)))
    speeds = []
    real_speed = SpindleController.prepare_speed
    monkeypatch.setattr(SpindleController, "prepare_speed", lambda self, rpm: (speeds.append(rpm),
                                                                               real_speed(self, rpm)))
    assert loop.request(duration_s=2.0)
    loop.run_until(lambda: loop.outcomes)
    assert loop.outcomes[0].success and loop.ctl.mode is Mode.TRACKING
    assert in_loop == [] and speeds == []          # neither the LQG design nor the speed design between samples
    assert loop.ctl.law.speed.rpm == RPM and len(loop.stored) == 1
