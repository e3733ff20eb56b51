"""Diagnosis conditioned on what the machine knows: known run-outs, compensation, the probes, calibration."""
import math

import numpy as np
import pytest
from plant_sim import ecat

from defect_analysis import calibration as C
from defect_analysis import conditioning as K
from defect_analysis import decision as V
from defect_analysis import diagnosis as D
from defect_analysis import marks as M
from defect_analysis import profile_analysis as A

pytestmark = pytest.mark.unit

RUNOUT_UM = np.array([0.0, 3.0, 1.0, 5.0])  # knife 0..3, + = proud


def _imbalance_with_runouts(psi=0.3, vib_um=5.0, feed=600.0, revs=5):
    params = ecat.CuttingParams(tuple(75.0 + RUNOUT_UM * 1e-3), feed, 3000.0, vib_um, 1.0, psi)
    surface = ecat.simulate_surface(params, revs=revs)
    x, z = ecat.resample_uniform(surface, 0.01, exact=False)
    return surface, x, z + np.random.default_rng(3).normal(0, 0.1, z.size)


def test_known_runouts_turn_a_run_out_look_alike_back_into_once_per_rev():
    surface, x, z = _imbalance_with_runouts()
    blind = D.diagnose(x, z, 4, 3000, 600, 75.0)
    assert blind.vibration_class == "twice_per_rev"      # the surface alone: run-outs plus imbalance
    assert any("run-outs not known" in n for n in blind.notes)
    t = surface.marks
    known = D.diagnose(x, z, 4, 3000, 600, 75.0, knife_runouts_um=RUNOUT_UM,
                       knife_of_slot=lambda m: K.knife_of_slot(m, t.x_mm, t.knife), conditioned_on="test")
    assert known.vibration_class == "once_per_rev"
    assert known.amplitude_um == pytest.approx(5.0, rel=0.1)
    assert known.surface_amplitude_um == pytest.approx(5.0, rel=0.1)
    assert sorted(known.removed_offset_um) == pytest.approx(sorted(RUNOUT_UM))
    assert any("known run-outs removed (test" in n for n in known.notes)
    assert not any("run-outs not known" in n for n in known.notes)


def test_the_knife_map_follows_the_measured_marks():
    surface, x, z = _imbalance_with_runouts()
    a = A.analyse_profile(x, z, 4, 3000, 600, 75.0)
    t = surface.marks
    order = K.knife_of_slot(a.marks, t.x_mm, t.knife)
    first = int(t.knife[np.argmin(np.abs(t.x_mm - a.marks.x_mm[0]))])
    assert list(order) == [(first + s) % 4 for s in range(4)]
    assert K.knife_of_slot(a.marks, [], []) is None


def test_compensation_leaves_only_what_the_reach_clipped():
    r = [0.0, 3.0, 1.0, 5.0]
    assert list(K.effective_runouts_um(r, compensated=False)) == r
    assert list(K.effective_runouts_um(r, compensated=True, clipped_um=[0, 0, 0, 1.5])) == [0, 0, 0, 1.5]
    assert list(K.effective_runouts_um(r, compensated=True)) == [0, 0, 0, 0]


def test_probe_demodulation_and_the_disagreement_note():
    th = np.linspace(0, 6 * 2 * math.pi, 6 * 20, endpoint=False)
    a = 4.0 * np.cos(th + 0.3) + 1.0
    b = 4.0 * np.sin(th + 0.3) - 2.0
    assert K.probe_once_per_rev_um(np.mod(th, 2 * math.pi), a, b) == pytest.approx(4.0, rel=1e-6)
    assert math.isnan(K.probe_once_per_rev_um(th[:20], a[:20], b[:20]))   # one revolution is not enough
    assert K.compare_amplitudes(5.0, 4.0) is None
    assert "worn" in K.compare_amplitudes(5.0, 0.1)
    assert "do not record" in K.compare_amplitudes(0.2, 5.0)
    surface, x, z = _imbalance_with_runouts()
    t = surface.marks
    d = D.diagnose(x, z, 4, 3000, 600, 75.0, knife_runouts_um=RUNOUT_UM, probe_amplitude_um=0.05,
                   knife_of_slot=lambda m: K.knife_of_slot(m, t.x_mm, t.knife))
    assert any(n.startswith("probes: 0.05 um") for n in d.notes)
    assert any("the probes 0.05 um" in n for n in d.notes)


def test_isotonic_calibration_is_monotone_and_shrunk():
    raw = [0.4] * 10 + [0.6] * 10 + [0.7] * 10 + [0.95] * 10
    right = [True] * 5 + [False] * 5 + [True] * 2 + [False] * 8 + [True] * 10 + [True] * 10
    cal = C.fit_isotonic(raw, right)
    values = [cal.apply(v) for v in (0.4, 0.6, 0.7, 0.95)]
    assert values == sorted(values) and values[-1] < 1.0
    assert cal.apply(0.4) == cal.apply(0.6)            # the violators were pooled
    table = C.reliability_table([0.85] * 4 + [0.95] * 2, [True, True, True, False, True, True])
    assert table[0] == {"bin": [0.8, 0.9], "count": 4, "right_fraction": 0.75, "mean_confidence": 0.85}


def test_the_packaged_calibration_loads_and_maps_agreement_upwards():
    cal = C.load_packaged()
    assert cal is not None and cal.metadata["seed"] != 20240 and cal.metadata["scored"] >= 200
    assert cal.apply(0.45) < cal.apply(0.95) <= 1.0


@pytest.mark.scenario
@pytest.mark.parametrize("psi, visible", [(-0.7, 3), (1.0, 2)])
def test_table_8_7_runouts_at_one_mm_pitch(psi, visible):
    """The demo's vibration step geometry (Table 8.7 run-outs, knife 2 recessed 12 um, 1 mm pitch, 5 um once
    per revolution): rebuilt from the marks without the run-outs, three knives' levels fix the imbalance; with
    two the diagnosis says they cannot."""
    r = np.array([0.0, -12.0, -2.0, 1.0])
    surface = ecat.simulate_surface(ecat.CuttingParams(tuple(60.0 + r * 1e-3), 200.0, 3000.0, 5.0, 1.0, psi), revs=6)
    x, z = ecat.resample_uniform(surface, 0.01, exact=False)
    z = z + np.random.default_rng(1).normal(0, 0.1, z.size)
    assert len(surface.visible_knives) == visible
    t = surface.marks
    d = D.diagnose(x, z, 4, 3000, 200, 60.0, knife_runouts_um=r,
                   knife_of_slot=lambda m: K.knife_of_slot(m, t.x_mm, t.knife))
    if visible == 3:
        assert D.diagnose(x, z, 4, 3000, 200, 60.0).vibration_class == "twice_per_rev"
        assert d.vibration_class == "once_per_rev" and d.amplitude_um == pytest.approx(5.0, rel=0.1)
    else:
        assert any("only 2 knives leave marks" in n and "probes" in n for n in d.notes)


# --- what the run-outs' stated error allows: the detection limit, the probes' word, a measurement apart ----------
TABLE_8_7_UM = np.array([0.0, -12.0, -2.0, 1.0])


def _even_marks(knives=4, revs=6, pitch_mm=2.0):
    n = knives * revs
    z = np.zeros(n)
    x = pitch_mm * np.arange(n)
    return M.CutterMarks.build(x, np.full(n, pitch_mm), np.ones(n), x - 0.5 * pitch_mm, x + 0.5 * pitch_mm,
                               z + 1, z + 1, z, slot=np.arange(n) % knives, knife_count=knives, pitch_mm=pitch_mm)


def test_the_gauge_bound_maps_through_the_fit_to_a_worst_case_amplitude():
    """Four evenly spaced knives, each with as many marks: the once-per-rev fit is (2/N) sum_k e_k exp(i theta_k),
    so |e_k| <= E fakes at most (2/4) E sqrt(5) with the reference knife exact (knives at 90, 180, 270 deg:
    max over phi of 2|sin phi| + |cos phi|), (2/4) E 2 sqrt(2) if every knife errs; twice per rev at the
    Nyquist rate: the cosine alone, (1/4) |sum_k (-1)^k e_k| <= (1/4) 3 E."""
    marks = _even_marks()
    order, rpm = np.arange(4), 1500.0
    feed = marks.pitch_mm * 4 * rpm / 60.0
    amp = lambda m, ref: K.runout_error_amplitude_um(marks, order, m, feed, rpm, 2.5, ref)  # noqa: E731
    assert amp(1.0, 0) == pytest.approx(0.5 * 2.5 * math.sqrt(5), rel=1e-5)
    assert amp(1.0, None) == pytest.approx(0.5 * 2.5 * 2 * math.sqrt(2), rel=1e-5)
    assert amp(2.0, 0) == pytest.approx(0.25 * 3 * 2.5, rel=1e-5)
    assert K.runout_error_amplitude_um(marks, order, 1.0, feed, rpm, 0.0, 0) == 0.0   # exact run-outs
    assert K.runout_error_amplitude_um(marks, order, 4.0, feed, rpm, 2.5, 0) == 0.0   # invisible rate


def _gauge_case(err_um, vib_um, error_bound_um=2.5, probe_um=math.nan):
    """The cutting-imbalance cutterhead (Table 8.7 run-outs, 2 mm pitch at 1500 rpm) after removing a gauge
    reading that is off by ``err_um`` per knife (knife 0 the reference: 0)."""
    params = ecat.CuttingParams(tuple(60.0 + TABLE_8_7_UM * 1e-3), 200.0, 1500.0, vib_um, 1.0, 0.3)
    s = ecat.simulate_surface(params, revs=6)
    x, z = ecat.resample_uniform(s, 0.01, exact=False)
    z = z + np.random.default_rng(1).normal(0, 0.1, z.size)
    t = s.marks
    return D.diagnose(x, z, 4, 1500.0, 200.0, 60.0, knife_runouts_um=TABLE_8_7_UM + np.asarray(err_um),
                      runout_error_um=error_bound_um, runout_reference_knife=0, probe_amplitude_um=probe_um,
                      knife_of_slot=lambda m: K.knife_of_slot(m, t.x_mm, t.knife))


def test_a_residual_just_below_the_detection_limit_is_none_just_above_once_per_rev():
    worst = [0.0, 2.5, 2.5, -2.5]         # a vertex of the +-2.5 um box near the once-per-rev worst case
    below = _gauge_case(worst, 0.0)
    assert 2.7 < below.surface_amplitude_um < below.detection_limit_um < 3.0     # 2.8 um of gauge error alone
    assert below.vibration_class == "none"
    assert any("detection limit" in n and "the run-outs' errors can leave" in n for n in below.notes)
    above = _gauge_case([0.0] * 4, 3.0)   # an exact reading, a 3 um imbalance: above the same 2.8 um limit
    assert above.detection_limit_um == pytest.approx(below.detection_limit_um, abs=0.05)
    assert above.vibration_class == "once_per_rev" and above.amplitude_um == pytest.approx(3.0, rel=0.05)
    # the same worst-case reading without a stated error: the 2.8 um pattern is called a vibration
    assert _gauge_case(worst, 0.0, error_bound_um=0.0).vibration_class != "none"
    assert V.Diagnosis.__dataclass_fields__["detection_limit_um"] and "detection_limit_um" in below.to_json_dict()


def test_the_probes_disagreeing_is_a_finding_and_lowers_a_contradicted_confidence():
    # below the limit, probes quiet: "none" agrees with them; the surface's pattern is named as run-out
    none = _gauge_case([0.0, 2.5, 2.5, -2.5], 0.0, probe_um=0.06)
    assert none.vibration_class == "none"
    assert any("the probes 0.06 um: below the detection limit" in n and "knife run-out" in n for n in none.notes)
    assert not any("contradict" in n for n in none.notes)
    # a 5 um once-per-rev surface: probes that agree leave the score, probes that see nothing drop it a tier
    agree = _gauge_case([0.0] * 4, 5.0, probe_um=4.0)
    quiet = _gauge_case([0.0] * 4, 5.0, probe_um=0.06)
    assert agree.vibration_class == quiet.vibration_class == "once_per_rev"
    assert not any("contradict" in n for n in agree.notes)
    assert quiet.raw_confidence < agree.raw_confidence and quiet.raw_confidence in V.RAW_TIERS
    assert quiet.confidence <= agree.confidence
    assert any("contradict the diagnosis" in n for n in quiet.notes)
    assert any("worn or moved knife" in n for n in quiet.notes)
    assert K.probe_contradicts("none", 0.0, 3.5, limit_um=2.8) and not K.probe_contradicts("none", 0.0, 2.0, 2.8)
    assert not K.probe_contradicts("twice_per_rev", 3.0, 0.0)


def test_a_measurement_given_apart_from_the_reference_is_removed_even_without_compensation():
    r = [0.0, -12.0, -2.0, 1.0]
    zero = [0.0] * 4
    # a zero reference tracked (imbalance cancellation only): the knives' measured run-outs are all left
    assert list(K.effective_runouts_um(zero, True, [0.0] * 4, measured_um=r)) == r
    assert list(K.effective_runouts_um(zero, False, measured_um=r)) == r
    # the measurement as the reference, 1 um clipped off knife 1: only that is left
    assert list(K.effective_runouts_um(r, True, [0.0, -1.0, 0.0, 0.0], measured_um=r)) == [0.0, -1.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="3 values for 4 knives"):
        K.effective_runouts_um(zero, False, measured_um=r[:3])


@pytest.mark.scenario
def test_two_knives_leaving_marks_the_envelope_with_the_known_runouts_decides_and_the_probes_vouch():
    """The demo's uncancelled step geometry (Table 8.7 knives at 1 mm pitch, 6.25 um once per revolution): two
    knives leave marks, so their levels cannot fix the imbalance; the lower envelope of every pass, each at its
    knife's gauge reading (off by up to 2 um here), uses the hidden passes too.  One witness: the lowest tier,
    raised when the probes see the same amplitude."""
    gauge_um = np.array([0.0, -11.0, 0.0, 0.0])         # the dial gauge's reading of seed 0
    params = ecat.CuttingParams(tuple(60.0 + TABLE_8_7_UM * 1e-3), 200.0, 3000.0, 6.25, 1.0, 1.0)
    s = ecat.simulate_surface(params, revs=6)
    x, z = ecat.resample_uniform(s, 0.01, exact=False)
    z = z + np.random.default_rng(0).normal(0, 0.2, z.size)
    t = s.marks
    assert len(s.visible_knives) == 2

    def run(probe_um):
        return D.diagnose(x, z, 4, 3000.0, 200.0, 60.0, knife_runouts_um=gauge_um, runout_error_um=2.5,
                          runout_reference_knife=0, probe_amplitude_um=probe_um,
                          knife_of_slot=lambda m: K.knife_of_slot(m, t.x_mm, t.knife))
    alone, vouched = run(math.nan), run(5.5)
    for d in (alone, vouched):
        assert d.vibration_class == "once_per_rev" and d.amplitude_um == pytest.approx(6.25, rel=0.25)
        assert any("lower-envelope fit of the profile with the known run-outs" in n for n in d.notes)
    assert alone.raw_confidence == V.RAW_TIERS[0] < vouched.raw_confidence == V.RAW_TIERS[2]
