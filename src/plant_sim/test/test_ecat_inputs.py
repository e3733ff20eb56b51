"""ECAT / CAT simulator inputs: depth of cut, vibration components, sampled trajectories, knife angles,
uniform resampling and parameter validation (the thesis-table checks are in ``test_ecat.py``)."""
import math

import numpy as np
import pytest

from planer_tools.thesis_reference import load_tables
from plant_sim.ecat import (CuttingParams, CuttingParamsError, Vibration, default_revs,
                            knife_paths, pitch_mm, resample_uniform, simulate_surface,
                            simulate_trajectory, validate_params)

pytestmark = pytest.mark.unit

TABLES = load_tables()


def _params(entry, **override):
    p = dict(entry["params"], **override)
    return CuttingParams(tuple(p["radii_mm"]), p["feed_mm_s"], p["rpm"], p.get("vib_um", 0.0),
                         p.get("vib_per_rev", 1.0), p.get("psi_rad", -math.pi / 2))


# --- depth of cut (eq. 3.27) -------------------------------------------------------------------

def test_depth_of_cut_at_or_above_peak_to_peak_changes_nothing():
    params = _params(TABLES["table_3_4"])
    free = simulate_surface(params, revs=3)
    peak = free.height_um.max()
    for doc in (peak, peak + 1, 500.0):
        cut = simulate_surface(CuttingParams(**{**params.__dict__, "depth_of_cut_um": doc}),
                               revs=3)
        assert np.array_equal(cut.height_um, free.height_um)
        assert cut.marks == free.marks


def test_shallow_depth_of_cut_flattens_cusps_to_the_uncut_level():
    params = CuttingParams((70.0,) * 6, 768, 4800, depth_of_cut_um=2.0)
    surface = simulate_surface(params, model="cat", revs=3)
    assert surface.height_um.max() == pytest.approx(2.0, abs=1e-9)  # eq. 3.27: y = d_c above
    # Each mark is now the chord of its arc at 2 um: width 2*sqrt(2 R d - d^2).
    r, d = 70.0, 2e-3
    chord = 2 * math.sqrt(2 * r * d - d * d)
    assert [m.width_mm for m in surface.marks] == pytest.approx([chord] * 18, abs=1e-9)
    assert [m.height_um for m in surface.marks] == pytest.approx([2.0] * 18, abs=1e-6)
    # Flat lands of uncut wood fill the rest of each pitch.
    gaps = [b.left_mm - a.right_mm for a, b in zip(surface.marks, surface.marks[1:])]
    assert gaps == pytest.approx([1.6 - chord] * 17, abs=1e-9)


def test_depth_of_cut_removes_a_knife_that_never_reaches_the_wood():
    params = _params(TABLES["table_3_4"])
    free = simulate_surface(params, model="cat", revs=3)
    knife1_bottom = min(m.bottom_um for m in free.marks if m.knife == 0)
    assert knife1_bottom == pytest.approx(8.0, abs=1e-6)  # 2 x 4 um above knife 3
    cut = simulate_surface(CuttingParams(**{**params.__dict__, "depth_of_cut_um": 6.0}),
                           model="cat", revs=3)
    assert cut.visible_knives == (1, 2, 3)  # 0-based: thesis knives 2, 3, 4
    assert cut.height_um.max() == pytest.approx(6.0, abs=1e-9)


# --- several revolutions, vibration components, trajectories -----------------------------------

def test_once_per_two_revolutions_pattern_repeats_every_two_revolutions():
    params = CuttingParams((75.0,) * 4, 600, 3000, vib_um=5, vib_per_rev=0.5)
    assert default_revs(params) == 2  # K = 2 (eq. 3.19-3.23)
    surface = simulate_surface(params, revs=5)
    by = {(int(m.knife), int(m.revolution)): m.width_mm for m in surface.marks}
    assert by[(1, 0)] == pytest.approx(by[(1, 2)], abs=1e-9)
    assert by[(2, 1)] == pytest.approx(by[(2, 3)], abs=1e-9)
    assert abs(by[(2, 1)] - by[(2, 2)]) > 0.1


def test_two_components_in_phase_add_like_one():
    params = CuttingParams((60.0,) * 4, 300, 3000, vib_um=1.5, vib_per_rev=1)
    split = simulate_surface(params, vibrations=(Vibration(2.5, 1),), revs=3)
    whole = simulate_surface(CuttingParams((60.0,) * 4, 300, 3000, 4, 1), revs=3)
    assert split.marks.width_mm == pytest.approx(whole.marks.width_mm, abs=1e-9)
    assert split.marks.height_um == pytest.approx(whole.marks.height_um, abs=1e-9)


@pytest.mark.parametrize("model", ["cat", "ecat"])
def test_sampled_trajectory_reproduces_sinusoidal_vibration(model):
    params = _params(TABLES["table_3_4"])
    reference = simulate_surface(params, model=model, revs=3)
    omega = 2 * math.pi * params.rpm / 60
    period = 60 / params.rpm
    t = np.arange(-1.2 * period, 4.2 * period, 2e-6)  # with the lead-in and lead-out revolution
    phase = omega * params.vib_per_rev * t + params.psi_rad
    still = CuttingParams(params.radii_mm, params.feed_mm_s, params.rpm)
    traj = simulate_trajectory(still, t, params.vib_um * np.cos(phase),
                               params.vib_um * np.cos(phase + math.pi / 2), model=model, revs=3,
                               t0_s=0.0)
    assert traj.marks.width_mm == pytest.approx(reference.marks.width_mm, abs=2e-5)
    assert traj.marks.height_um == pytest.approx(reference.marks.height_um, abs=2e-4)


def test_trajectory_horizontal_motion_matters_only_in_ecat():
    still = CuttingParams((75.0,) * 4, 600, 3000)
    t = np.linspace(0, 0.06, 601)
    push = 8.0 * np.sin(2 * math.pi * 50 * t)  # 8 um horizontal, once per revolution
    zero = np.zeros_like(t)
    for model, should_change in (("cat", False), ("ecat", True)):
        base = simulate_trajectory(still, t, zero, zero, model=model, revs=3)
        moved = simulate_trajectory(still, t, zero, push, model=model, revs=3)
        change = np.abs(moved.marks.width_mm - base.marks.width_mm).max()
        assert (change > 1e-3) == should_change, (model, change)


def test_constant_offset_trajectory_only_shifts_heights_reference():
    still = CuttingParams((70, 70, 70.003, 70, 70.002, 70), 768, 4800)
    t = np.array([0.0, 1.0])
    lifted = simulate_trajectory(still, t, [25.0, 25.0], [0.0, 0.0], revs=3)
    plain = simulate_surface(still, revs=3)
    assert lifted.marks.height_um == pytest.approx(plain.marks.height_um, abs=1e-9)
    assert lifted.marks.width_mm == pytest.approx(plain.marks.width_mm, abs=1e-9)


def test_trajectory_defaults_fit_lead_in_revs_and_lead_out_into_the_samples():
    still = CuttingParams((75.0,) * 4, 600, 3000)
    t = np.linspace(0.3, 0.4, 11)  # 5 revolutions at 3000 rpm
    surface = simulate_trajectory(still, t, np.zeros_like(t))
    assert surface.revs == 3
    assert {m.revolution for m in surface.marks} == {0, 1, 2}
    # Knife 1 starts its first cut one revolution (0.02 s) after the first sample.
    first = next(m for m in surface.marks if m.knife == 0 and m.revolution == 0)
    assert first.x_mm == pytest.approx(600 * (0.32 + 0.02 / 4), abs=1e-9)


def test_uneven_knife_angles_move_the_cusps_not_the_widths():
    """Two equal knives 1001/2000 of a turn apart (Table 8.6 encoder counts 83 and 1084)."""
    e = TABLES["table_8_6_two_knife"]
    counts = e["knife_counts"]
    angle = (counts[1] - counts[0]) / 2000 * 2 * math.pi
    params = CuttingParams((60.0, 60.0), 240, 2400)
    surface = simulate_surface(params, model="cat", revs=2, knife_angles_rad=(0.0, angle))
    p = pitch_mm(params)
    lag_mm = params.feed_mm_s * (angle - math.pi) / (2 * math.pi * params.rpm / 60)
    for m in surface.marks:
        # Equal arcs meet half-way between centres: width stays p, the cusps shift.
        assert m.width_mm == pytest.approx(p, abs=1e-9)
        left = (p + lag_mm) / 2 if m.knife == 1 else (p - lag_mm) / 2
        assert m.x_mm - m.left_mm == pytest.approx(left, abs=1e-9)


def test_knife_angles_in_any_order_are_cut_in_time_order():
    radii = (75.0, 75.003, 75.0, 75.001)
    params = CuttingParams(radii, 600, 3000, 3, 1)
    even = simulate_surface(params, revs=2)
    # Knives numbered against the rotation: knife 2 trails by 3/4 turn, knife 4 by 1/4.
    renumbered = CuttingParams((radii[0], radii[3], radii[2], radii[1]), 600, 3000, 3, 1)
    angles = (0.0, 1.5 * math.pi, math.pi, 0.5 * math.pi)
    odd = simulate_surface(renumbered, revs=2, knife_angles_rad=angles)
    relabel = {0: 0, 1: 3, 2: 2, 3: 1}
    assert [relabel[k] for k in odd.marks.knife] == list(even.marks.knife)
    assert odd.marks.width_mm == pytest.approx(even.marks.width_mm, abs=1e-9)
    assert odd.marks.height_um == pytest.approx(even.marks.height_um, abs=1e-9)
    with pytest.raises(CuttingParamsError, match=r"knife_angles_rad\[1\]"):
        simulate_surface(renumbered, knife_angles_rad=(0.0, 7.0, 1.0, 2.0))


# --- outputs ---------------------------------------------------------------------------------

def test_resample_uniform_exact_and_interpolated_agree_within_tolerance():
    params = CuttingParams((75.0,) * 4, 600, 3000, 3, 1)
    surface = simulate_surface(params, revs=5, profile_tolerance_um=0.01)
    x, h = resample_uniform(surface, 0.01)
    assert x[0] == surface.x_mm[0] and np.allclose(np.diff(x), 0.01)
    assert x[-1] <= surface.x_mm[-1] + 1e-12
    _, h_lin = resample_uniform(surface, 0.01, exact=False)
    assert np.abs(h - h_lin).max() < 0.01
    assert np.abs(h - h_lin).max() > 1e-4  # linear interpolation really is approximate
    assert h.min() >= -1e-9 and np.all(np.isfinite(h))


def test_knife_paths_cover_the_lower_half_turn():
    params = CuttingParams((70.0, 70.003), 100, 3000)
    x, y, knife, rev = knife_paths(params, revs=2, points=181)
    assert x.shape == y.shape == (4, 181)
    assert list(knife) == [0, 1, 0, 1] and list(rev) == [0, 0, 1, 1]
    # theta = pi .. 2 pi: starts and ends level with the centre (y = R above the bottom).
    assert y[0, 0] == pytest.approx(70.003e3, abs=1e-6) and y[1, 90] == pytest.approx(0, abs=1e-6)
    assert np.all(np.diff(x, axis=1) > 0)


# --- validation ------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs,field", [
    (dict(radii_mm=()), "radii_mm"),
    (dict(radii_mm=(70.0, -1.0)), "radii_mm[1]"),
    (dict(radii_mm=(70.0, float("nan"))), "radii_mm[1]"),
    (dict(feed_mm_s=0.0), "feed_mm_s"),
    (dict(feed_mm_s=float("inf")), "feed_mm_s"),
    (dict(rpm=-3000.0), "rpm"),
    (dict(rpm=float("nan")), "rpm"),
    (dict(vib_um=-1.0), "vib_um"),
    (dict(vib_per_rev=0.0), "vib_per_rev"),
    (dict(psi_rad=float("nan")), "psi_rad"),
    (dict(depth_of_cut_um=0.0), "depth_of_cut_um"),
    (dict(feed_mm_s=1e6), "feed_mm_s"),
])
def test_validation_names_field_and_expectation(kwargs, field):
    base = dict(radii_mm=(70.0, 70.0), feed_mm_s=300.0, rpm=3000.0)
    params = CuttingParams(**{**base, **kwargs})
    with pytest.raises(CuttingParamsError) as info:
        validate_params(params)
    assert isinstance(info.value, ValueError)
    assert info.value.field == field
    assert str(info.value).startswith(field + ":") and "expected" in str(info.value)
    with pytest.raises(CuttingParamsError):
        simulate_surface(params)


def test_trajectory_validation():
    still = CuttingParams((75.0,) * 4, 600, 3000)
    with pytest.raises(CuttingParamsError, match="strictly increasing"):
        simulate_trajectory(still, [0.0, 0.0, 1.0], [0.0, 1.0, 2.0])
    with pytest.raises(CuttingParamsError, match=r"trajectory.vertical_um\[1\]"):
        simulate_trajectory(still, [0.0, 0.5, 1.0], [0.0, float("nan"), 2.0])
    with pytest.raises(CuttingParamsError, match="as long as times_s"):
        simulate_trajectory(still, [0.0, 0.5, 1.0], [0.0, 1.0])


@pytest.mark.parametrize("spacing_mm", [0.01, 0.005, 0.003, 0.1])
def test_uniform_resampling_is_finite_to_the_last_point(spacing_mm):
    params = CuttingParams((75.0,) * 4, 600.0, 3000.0, vib_um=13.0, vib_per_rev=1.0)
    surface = simulate_surface(params, revs=5)
    for exact in (True, False):
        x, h = resample_uniform(surface, spacing_mm, exact=exact)
        assert np.all(np.isfinite(h)) and x[-1] <= surface.x_mm[-1]


@pytest.mark.parametrize("model", ["cat", "ecat"])
def test_components_of_different_rates_equal_their_sampled_sum(model):
    """Once per revolution plus once per two revolutions plus 3 per revolution at other phases: the
    pattern repeats after the least common multiple (2 revolutions), and the analytic components
    cut the same marks as their sum given as a sampled trajectory."""
    still = CuttingParams((70.0, 70.004, 70.0, 70.002), 400.0, 4000.0)
    parts = (Vibration(2.0, 1.0, -math.pi / 2), Vibration(1.0, 0.5, 0.3), Vibration(0.5, 3.0, 1.1))
    assert default_revs(still, parts) == 2
    reference = simulate_surface(still, vibrations=parts, model=model, revs=4)
    omega = 2 * math.pi * still.rpm / 60
    period = 60 / still.rpm
    t = np.arange(-1.2 * period, 6.2 * period, 2e-6)
    vertical = sum(v.amplitude_um * np.cos(omega * v.per_rev * t + v.psi_rad) for v in parts)
    horizontal = sum(v.amplitude_um * np.cos(omega * v.per_rev * t + v.psi_rad + math.pi / 2) for v in parts)
    traj = simulate_trajectory(still, t, vertical, horizontal, model=model, revs=4, t0_s=0.0)
    assert len(traj.marks) == len(reference.marks) >= 12
    assert traj.marks.width_mm == pytest.approx(reference.marks.width_mm, abs=2e-5)
    assert traj.marks.height_um == pytest.approx(reference.marks.height_um, abs=2e-4)
    assert [m.knife for m in traj.marks] == [m.knife for m in reference.marks]


@pytest.mark.parametrize("params, field", [
    (CuttingParams((75.0,) * 4, 1e-12, 3000.0), "feed_mm_s"),            # pitch 5e-15 mm: no marks
    (CuttingParams((75.0,) * 4, 200.0, 1e12), "feed_mm_s"),
    (CuttingParams((75.0,) * 4, 200.0, 3000.0, 13.0, 1e9), "vib_per_rev"),
    (CuttingParams((75.0,) * 4, 200.0, 3000.0, 1.0, 1.0, 1e300), "psi_rad"),
    (CuttingParams((75.0,) * 4, 200.0, 3000.0, depth_of_cut_um=1e9), "depth_of_cut_um"),
    (CuttingParams((1e300,), 200.0, 3000.0), "radii_mm[0]"),
])
def test_degenerate_geometry_is_refused_not_simulated(params, field):
    with pytest.raises(CuttingParamsError) as err:
        validate_params(params)
    assert err.value.field == field


def test_a_typed_decimal_period_repeats_like_the_fraction():
    assert default_revs(CuttingParams((75.0,) * 4, 200.0, 3000.0, 3.0, 0.3333333)) == 3
