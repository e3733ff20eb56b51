"""SpindleController safety and API: clamp, slew, watchdog, dropouts, references, index, modes."""
import math

import numpy as np
import pytest

from planer_tools import thesis_reference
from spindle_control.controller import ControllerConfig, ControllerConfigError, Mode, Sample, SpindleController
from spindle_control.plant_model import StateSpaceModel
from spindle_control.lqg import NotControllableError, NotObservableError
from spindle_control.reference import ReferenceError, RunoutReference, table_8_1_reference

pytestmark = pytest.mark.unit


def appendix_b_model():
    """The thesis' identified Appendix B model: a published plant model the tests know."""
    t = thesis_reference.table("appendix_b_model")
    return StateSpaceModel(t["A"], t["B"], t["C"], t["F"], t["Ts_s"], source="Appendix B")


TS = 1e-3
S2 = math.sqrt(2.0)


def volts(cmd):
    """(V_B, V_D, saturated) of a Command."""
    return cmd.voltage_b_v, cmd.voltage_d_v, cmd.saturated


class Feed:
    """Synthetic sample stream: constant speed, encoder from the index, probes for a vertical y."""

    def __init__(self, ctl, rpm=3000.0, index_after=0, start_count=0):
        self.ctl, self.rpm, self.k = ctl, rpm, 0
        self.count = start_count
        self.index_after = index_after
        self.dcount = 2000 * rpm / 60 * TS

    def sample(self, y_um=0.0, index=None, a=None, b=None, k=None, t=None):
        self.k += 1
        self.count = (self.count + self.dcount) % 2000
        seen = (self.k > self.index_after) if index is None else index
        a = y_um / S2 if a is None else a
        b = y_um / S2 if b is None else b
        if k is not None:
            self.k = k
        kk = self.k
        stamp = self.k * TS if t is None else t
        return volts(self.ctl.update(Sample(kk, int(self.count), seen, a, b, self.rpm, stamp)))

    def run(self, n, **kw):
        return [self.sample(**kw) for _ in range(n)]


def controller(**cfg):
    cfg.setdefault("alpha", 1e4)          # a stiff loop, so that the safety limits are reached
    cfg.setdefault("rho", 1e4)
    cfg.setdefault("horizon_samples", 0)  # the watchdog's own window (a horizon lengthens it: test_horizon.py)
    return SpindleController(ControllerConfig(**cfg), appendix_b_model())


def test_push_pull_and_finite_output():
    ctl = controller()
    out = Feed(ctl).run(50, y_um=0.5)
    for vb, vd, sat in out:
        assert vb == -vd and math.isfinite(vb) and isinstance(sat, bool)


def test_voltage_clamp_150_v():
    ctl = controller(slew_limit_v_per_s=1e7)
    out = Feed(ctl).run(200, y_um=-500.0)        # a huge error the actuators cannot correct
    volts = np.array([vd for _, vd, _ in out])
    assert np.max(np.abs(volts)) == pytest.approx(150.0)
    assert any(sat for _, _, sat in out)
    assert ctl.status().saturation_count > 0


def test_slew_limit_per_period():
    ctl = controller(slew_limit_v_per_s=1e4)     # 10 V per 1 ms period
    out = Feed(ctl).run(100, y_um=-50.0)
    volts = np.array([0.0] + [vd for _, vd, _ in out])
    assert np.max(np.abs(np.diff(volts))) <= 10.0 + 1e-9
    assert any(sat for _, _, sat in out)


def test_default_slew_is_100_v_per_period():
    ctl = controller()
    volts = np.array([0.0] + [vd for _, vd, _ in Feed(ctl).run(50, y_um=-500.0)])
    assert np.max(np.abs(np.diff(volts))) == pytest.approx(100.0)


def test_watchdog_trips_within_5_periods_and_outputs_0_v():
    ctl = controller()
    f = Feed(ctl)
    f.run(20, y_um=1.0)
    t_last = f.k * TS
    assert ctl.watchdog(t_last + 4.9 * TS) is False and ctl.mode is Mode.TRACKING
    assert ctl.watchdog(t_last + 5.1 * TS) is True
    st = ctl.status()
    assert st.mode is Mode.FAULT and "watchdog" in st.fault_reason and st.watchdog_trips == 1
    assert f.sample(y_um=1.0) == (0.0, 0.0, False)         # latched: 0 V
    ctl.reset_fault()
    assert ctl.mode is Mode.TRACKING


def test_on_timeout_path():
    ctl = controller()
    Feed(ctl).run(5, y_um=1.0)
    assert volts(ctl.on_timeout()) == (0.0, 0.0, False)
    assert ctl.mode is Mode.FAULT and "timeout" in ctl.status().fault_reason


def test_gap_of_5_sample_indices_is_a_fault():
    ctl = controller()
    f = Feed(ctl)
    f.run(10)
    f.sample(k=f.k + 5)                            # 4 samples missing: counted as dropouts
    assert ctl.mode is Mode.TRACKING and ctl.status().dropouts == 4
    assert f.sample(k=f.k + 6) == (0.0, 0.0, False)  # 5 missing: the stream stopped for 5 periods
    assert ctl.mode is Mode.FAULT and "missing" in ctl.status().fault_reason


def test_duplicate_sample_is_answered_again():
    ctl = controller()
    f = Feed(ctl)
    last = f.run(10, y_um=0.3)[-1]
    assert volts(ctl.update(Sample(f.k, 0, True, 0.0, 0.0, 3000.0, 1.0))) == last


@pytest.mark.parametrize("bad", [dict(a=math.nan), dict(b=math.inf), dict(a=-math.inf), dict(a="garbage")])
def test_nonfinite_sample_is_a_dropout_never_nan_out(bad):
    ctl = controller()
    f = Feed(ctl)
    f.run(20, y_um=0.5)
    vb, vd, _ = f.sample(**bad)
    assert math.isfinite(vb) and math.isfinite(vd)
    assert ctl.mode is Mode.TRACKING and ctl.status().dropouts == 1
    f.run(10, y_um=0.5)
    for _ in range(5):
        f.sample(**bad)
    assert ctl.mode is Mode.FAULT and "consecutive invalid" in ctl.status().fault_reason
    assert f.sample(y_um=0.5) == (0.0, 0.0, False)


def test_bad_encoder_and_rpm_are_dropouts():
    ctl = controller()
    f = Feed(ctl)
    f.run(5)
    ctl.update(Sample(f.k + 1, 2500, True, 0.0, 0.0, 3000.0, 0.1))
    ctl.update(Sample(f.k + 2, 10, True, 0.0, 0.0, math.nan, 0.1))
    assert ctl.status().dropouts == 2 and ctl.mode is Mode.TRACKING


def _boundary(f, n_max=100, **kw):
    """Run until the encoder wraps (a revolution boundary)."""
    for _ in range(n_max):
        before = f.count
        f.sample(**kw)
        if f.count < before:
            return
    raise AssertionError("no boundary")


def test_reference_switches_at_a_revolution_boundary_and_bad_ones_are_refused():
    ctl = controller()
    f = Feed(ctl, start_count=300)
    f.run(3)
    good = table_8_1_reference(3000, revision=7)
    ctl.set_reference(good)
    assert ctl.reference is None                  # not before the boundary
    _boundary(f)
    assert ctl.reference is good and ctl.status().reference_revision == 7
    bad = RunoutReference((0.0, math.nan, 5.0, 0.0), (60, 560, 1060, 1560), 0)
    with pytest.raises(ReferenceError) as err:
        ctl.set_reference(bad)
    assert "NaN" in err.value.reason
    for bad in (RunoutReference((1.0, 2.0), (0, 1000), 0),                                  # knife count
                RunoutReference((0.0, 150.0, 0.0, 0.0), (60, 560, 1060, 1560), 0)):           # beyond reach
        with pytest.raises(ReferenceError):
            ctl.set_reference(bad)
    f.run(30)
    st = ctl.status()
    assert ctl.reference is good and st.rejected_references == 3
    assert "refused" in st.fault_reason and st.mode is Mode.TRACKING
    newer = table_8_1_reference(3000, revision=8)
    ctl.set_reference(newer)
    assert ctl.status().fault_reason == ""
    _boundary(f)
    assert ctl.reference is newer


def test_no_runout_tracking_before_the_index():
    ctl = controller()
    f = Feed(ctl, index_after=10_000)             # index never seen
    ctl.set_reference(table_8_1_reference(3000))
    out = f.run(300, y_um=0.0)
    assert ctl.reference is None and not ctl.status().index_seen
    assert max(abs(vd) for _, vd, _ in out) < 1e-9    # only vibration feedback: y = 0 -> 0 V
    # vibration feedback still acts before the index
    vd = f.run(5, y_um=2.0)[-1][1]
    assert vd < -1.0
    f.index_after = f.k                           # the index passes now
    f.run(120, y_um=0.0)
    assert ctl.reference is not None
    assert max(abs(vd) for _, vd, _ in f.run(20, y_um=0.0)) > 5.0   # run-out pulses are being driven


def test_controllability_and_observability_errors():
    a = np.diag([0.5, 0.3])
    with pytest.raises(NotControllableError):
        SpindleController(ControllerConfig(), StateSpaceModel(a, [1.0, 0.0], [1.0, 1.0], [1.0, 0.0]))
    ctl = controller()
    rev = ctl.gain_revision
    with pytest.raises(NotObservableError):
        ctl.set_model(StateSpaceModel(a, [1.0, 1.0], [1.0, 0.0], [1.0, 1.0]))
    assert ctl.gain_revision == rev and ctl.model is not None      # the old design stays


@pytest.mark.parametrize("kwargs, what", [
    (dict(alpha=0.0), "alpha"), (dict(beta=math.nan), "beta"), (dict(voltage_limit_v=200.0), "voltage_limit_v"),
    (dict(slew_limit_v_per_s=0.0), "slew_limit_v_per_s"), (dict(watchdog_periods=0), "watchdog_periods"),
    (dict(kr=math.inf), "kr"), (dict(lag_advance_s=-1.0), "lag_advance_s"), (dict(learning="yes"), "learning"),
    (dict(feedforward=1), "feedforward"), (dict(learning_gain=5.0), "learning_gain"),
    (dict(rearm_after_samples=-1), "rearm_after_samples"), (dict(rearm_after_samples=2.5), "rearm_after_samples"),
])
def test_config_validation(kwargs, what):
    with pytest.raises(ControllerConfigError) as err:
        ControllerConfig(**kwargs)
    assert err.value.what == what and str(err.value).startswith(f"ControllerConfig.{what} = ")


def test_status_fields():
    ctl = controller()
    Feed(ctl).run(100, y_um=0.2)
    d = ctl.status().to_dict()
    for key in ("mode", "rms_tracking_error_um", "vibration_amplitude_um", "model_revision", "gain_revision",
                "reference_revision", "samples_processed", "saturation_count", "rejected_references",
                "watchdog_trips", "fault_reason"):
        assert key in d
    assert d["samples_processed"] == 100 and d["mode"] == "tracking"


def test_refuse_reference_from_outside_is_counted():
    ctl = controller()
    ctl.refuse_reference("unexpected publisher")
    st = ctl.status()
    assert st.rejected_references == 1 and "unexpected publisher" in st.fault_reason and st.mode is Mode.TRACKING


def test_losing_the_index_stops_tracking_until_it_is_seen_again():
    ctl = controller()
    f = Feed(ctl)
    ctl.set_reference(table_8_1_reference(3000))
    f.run(60)
    ref = ctl.reference
    assert ref is not None
    f.sample(index=False)                      # encoder driver restarted: position relative again
    assert ctl.reference is None
    f.run(60)                                  # index seen again -> the same reference returns at a boundary
    assert ctl.reference is ref


def test_prepare_speed_precomputes_and_rejects_nonsense():
    ctl = controller()
    ctl.prepare_speed(3000.0)
    assert ctl.status().harmonics == 9        # the full band (no narrowing without a blind_nyquist_fraction)
    with pytest.raises(ValueError):
        ctl.prepare_speed(math.nan)


def test_core_files_do_not_import_rclpy():
    import pathlib
    import spindle_control
    pkg = pathlib.Path(spindle_control.__file__).parent
    core = [p for p in pkg.glob("*.py") if not p.stem.endswith("_node") and p.stem != "ros_conversions"]
    assert len(core) >= 7
    for path in core:
        text = path.read_text()
        assert not any(f"{w} {m}" in text for w in ("import", "from") for m in ("rclpy", "planer_msgs")), path.name


# ---------------------------------------------------------------- stream faults re-arm
def _trip(ctl, f, kind):
    """Inject one stream fault; returns the commands answered from the fault on."""
    if kind == "invalid":
        return [f.sample(a=math.nan) for _ in range(5)]
    if kind == "gap":
        return [f.sample(k=f.k + 6)]
    if kind == "watchdog":
        assert ctl.watchdog(f.k * TS + 5.1 * TS) is True
        return []
    assert kind == "timeout"
    return [volts(ctl.on_timeout())]


def _tracking_with_reference(rearm):
    ctl = controller(rearm_after_samples=rearm)
    f = Feed(ctl, start_count=300)
    ref = table_8_1_reference(3000)
    ctl.set_reference(ref)
    out = f.run(100, y_um=0.0)
    assert ctl.reference is ref and ctl.status().index_seen
    assert max(abs(vd) for _, vd, _ in out[-20:]) > 5.0        # run-out pulses are being driven
    return ctl, f, ref


@pytest.mark.parametrize("kind, reason", [("invalid", "consecutive invalid"), ("gap", "missing"),
                                          ("watchdog", "no sample"), ("timeout", "timeout")])
def test_stream_fault_rearms_after_n_good_samples_and_reacquires_the_index_before_tracking(kind, reason):
    ctl, f, ref = _tracking_with_reference(rearm=50)
    tripped = _trip(ctl, f, kind)
    assert ctl.mode is Mode.FAULT and reason in ctl.status().fault_reason and ctl.status().watchdog_trips == 1
    if kind == "invalid":    # 0 V from the 5th invalid sample on, i.e. within 5 periods of the lost input
        assert tripped[-1] == (0.0, 0.0, False)
    held = f.run(49, y_um=0.0)
    assert ctl.mode is Mode.FAULT and all(c == (0.0, 0.0, False) for c in held)
    assert f.sample(y_um=0.0) == (0.0, 0.0, False)               # the 50th good sample re-arms, itself at 0 V
    st = ctl.status()
    assert st.mode is Mode.TRACKING and st.rearms == 1 and st.fault_reason == "" and reason in st.last_fault_reason
    assert not st.index_seen and st.index_acquired_sample == -1 and ctl.reference is None
    # before the controller sees the index go by: vibration regulation to 0 um only (y = 0 -> 0 V)
    while True:
        before = f.count
        vb, vd, _ = f.sample(y_um=0.0)
        if f.count < before:                                     # the encoder wrapped at this sample
            break
        assert vd == 0.0 and ctl.reference is None
    assert ctl.status().index_seen and ctl.status().index_acquired_sample == f.k
    assert ctl.reference is ref and ctl.status().reference_revision == ref.revision
    assert max(abs(vd) for _, vd, _ in f.run(40, y_um=0.0)) > 5.0    # tracking the run-out again


def test_after_a_rearm_the_output_starts_from_0_v_through_the_slew_limit():
    ctl = controller(rearm_after_samples=20)
    f = Feed(ctl)
    assert abs(f.run(50, y_um=-500.0)[-1][1]) == pytest.approx(150.0)   # saturated before the fault
    _trip(ctl, f, "invalid")
    f.run(20, y_um=-500.0)
    assert ctl.mode is Mode.TRACKING
    volts = np.array([0.0] + [vd for _, vd, _ in f.run(10, y_um=-500.0)])   # from 0 V ...
    assert np.max(np.abs(np.diff(volts))) <= 100.0 + 1e-9                      # ... through the slew limit
    assert abs(volts[1]) < 100.0 and abs(volts[-1]) == pytest.approx(150.0)


def test_rearm_zero_keeps_a_stream_fault_latched_until_reset():
    ctl, f, _ = _tracking_with_reference(rearm=0)
    _trip(ctl, f, "invalid")
    out = f.run(2000, y_um=0.0)
    st = ctl.status()
    assert st.mode is Mode.FAULT and st.rearms == 0 and all(c == (0.0, 0.0, False) for c in out)
    ctl.reset_fault()
    assert ctl.mode is Mode.TRACKING and not ctl.status().index_seen and ctl.reference is None


@pytest.mark.parametrize("bad", ["nan", "gap", "stall"])
def test_a_bad_sample_during_the_fault_restarts_the_rearm_count(bad):
    ctl, f, _ = _tracking_with_reference(rearm=50)
    _trip(ctl, f, "invalid")
    f.run(40)
    if bad == "nan":
        f.sample(a=math.nan)
    elif bad == "gap":
        f.sample(k=f.k + 2)                    # one index missing
    else:
        ctl.watchdog(f.k * TS + 5.1 * TS)      # the stream stalled again
    f.run(40)
    assert ctl.mode is Mode.FAULT and ctl.status().rearms == 0
    f.run(10)
    assert ctl.mode is Mode.TRACKING and ctl.status().rearms == 1


def test_stale_samples_during_the_fault_are_answered_0_v_and_do_not_count():
    ctl, f, _ = _tracking_with_reference(rearm=10)
    _trip(ctl, f, "invalid")
    f.run(9)
    assert volts(ctl.update(Sample(f.k - 3, 0, True, 0.0, 0.0, 3000.0, f.k * TS))) == (0.0, 0.0, False)
    assert ctl.mode is Mode.FAULT
    f.run(1)
    assert ctl.mode is Mode.TRACKING


def test_a_started_controller_acquires_the_index_itself_before_tracking():
    """A (re)started controller joins a stream whose driver saw the index long ago: no run-out until a wrap."""
    ctl = controller()
    f = Feed(ctl, start_count=1234)          # index_seen is true from the first sample on
    ref = table_8_1_reference(3000)
    ctl.set_reference(ref)
    first = True
    while True:
        before = f.count
        _, vd, _ = f.sample(y_um=0.0)
        if f.count < before and not first:
            break
        first = False
        assert vd == 0.0 and not ctl.status().index_seen and ctl.reference is None
    assert ctl.status().index_acquired_sample == f.k and ctl.reference is ref
    assert max(abs(vd) for _, vd, _ in f.run(40, y_um=0.0)) > 5.0


def test_live_limit_changes_apply_at_the_next_sample_and_never_beyond_150_v():
    ctl = controller()
    f = Feed(ctl)
    assert abs(f.run(30, y_um=-500.0)[-1][1]) == pytest.approx(150.0)
    change = ctl.prepare_live_change(voltage_limit_v=40.0, slew_limit_v_per_s=2e4)
    assert abs(f.sample(y_um=-500.0)[1]) == pytest.approx(150.0)    # prepared, not yet applied
    ctl.apply_live_change(change)
    volts = [abs(vd) for _, vd, _ in f.run(8, y_um=-500.0)]
    assert volts == pytest.approx([130.0, 110.0, 90.0, 70.0, 50.0, 40.0, 40.0, 40.0])   # 20 V/period down to 40 V
    for bad, what in ((dict(voltage_limit_v=151.0), "voltage_limit_v"), (dict(slew_limit_v_per_s=0.0),
                      "slew_limit_v_per_s"), (dict(learning_gain=math.nan), "learning_gain"),
                      (dict(knife_count=3), "knife_count")):
        with pytest.raises(ControllerConfigError) as err:
            ctl.prepare_live_change(**bad)
        assert err.value.what == what
    assert ctl.config.voltage_limit_v == 40.0 and ctl.config.knife_count == 4


def test_live_learning_gain_change_keeps_what_was_learned():
    ctl = controller()
    f = Feed(ctl)
    ctl.set_reference(table_8_1_reference(3000))
    f.run(200, y_um=0.0)
    learned = ctl.law.learning.coefficients.copy()
    step = ctl.law.learning.gain
    change = ctl.prepare_live_change(learning_gain=0.05)
    assert ctl.law.learning.gain == step                      # nothing changes before apply
    ctl.apply_live_change(change)
    assert ctl.config.learning_gain == 0.05 and 0 < ctl.law.learning.gain < step
    assert np.array_equal(ctl.law.learning.coefficients, learned)
    assert ctl.mode is Mode.TRACKING and ctl.reference is not None


def test_measured_lag_is_the_half_rise_time_of_the_model():
    """Section 8.2 advances the reference by the measured lag: the 50 % point of the step response."""
    from spindle_control.design import measured_lag_s
    delay = StateSpaceModel(a=np.eye(3, k=-1), b=np.array([1.0, 0.0, 0.0]),
                            c=np.array([0.0, 0.0, 0.2]), f=np.zeros(3))       # three samples of dead time
    assert measured_lag_s(delay) == pytest.approx(3e-3)
    first_order = StateSpaceModel(a=np.array([[0.8]]), b=np.array([0.2]), c=np.array([1.0]), f=np.zeros(1))
    # y_k = 1 - 0.8^k crosses 0.5 at k = ceil(ln 0.5 / ln 0.8) = 4 samples
    assert measured_lag_s(first_order) == pytest.approx(4e-3)
