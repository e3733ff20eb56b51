"""Section 5.3 (Fourier failure) and Table 5.1 cases, run through diagnose()."""
import math

import numpy as np
import pytest
from plant_sim import ecat

from defect_analysis import diagnosis as D
from defect_analysis import emd as E
from defect_analysis.gaussian_filter import gaussian_filter

pytestmark = pytest.mark.unit

T51 = dict(knives=4, rpm=3000.0, feed_mm_s=600.0, radius_mm=75.0)  # Table 5.1


def _profile(knives, radius_mm, feed_mm_s, rpm, vib_um=0.0, per_rev=1.0, psi=-math.pi / 2,
             revs=5, noise_um=0.0, seed=0, spacing=0.01):
    params = ecat.CuttingParams((radius_mm,) * knives, feed_mm_s, rpm, vib_um, per_rev, psi)
    surface = ecat.simulate_surface(params, revs=revs)
    x, z = ecat.resample_uniform(surface, spacing, exact=False)
    if noise_um:
        z = z + np.random.default_rng(seed).normal(0, noise_um, z.size)
    return surface, x, z


def test_table_5_1_matches_the_json(thesis_tables):
    t = thesis_tables["table_5_1_emd"]
    assert (t["knives"], t["rpm"], t["feed_mm_s"], t["radius_mm"]) == (4, 3000, 600, 75)


def test_case1_no_defect_imf1_is_the_profile_and_no_vibration():
    surface, x, z = _profile(4, 75, 600, 3000)
    r = E.decompose(z, 0.05)
    assert abs(np.ptp(r.imf(1)) - np.ptp(z)) < 0.1 * np.ptp(z)  # same peak-to-peak (Fig. 5.4b)
    assert np.ptp(r.imf(2)) < 0.05 * np.ptp(z)  # "a straight line at zero" (Fig. 5.4c)
    d = D.diagnose(x, z, 4, 3000, 600, 75)
    assert d.vibration_class == "none"


@pytest.mark.parametrize("per_rev,revs,cls", [(1.0, 5, "once_per_rev"), (2.0, 5, "twice_per_rev"),
                                              (0.5, 10, "once_per_two_revs")])
def test_cases_2_to_4_rate_and_amplitude(per_rev, revs, cls):
    # psi = 0 for twice per revolution: the default -pi/2 puts it at the Nyquist zero on 4 knives
    psi = 0.0 if per_rev == 2.0 else -math.pi / 2
    surface, x, z = _profile(4, 75, 600, 3000, 3.0, per_rev, psi, revs)
    d = D.diagnose(x, z, 4, 3000, 600, 75)
    assert d.vibration_class == cls
    assert abs(d.per_rev - per_rev) < 0.15 * per_rev  # eq. 5.8: 5 peaks in 5 revolutions etc.
    assert abs(d.amplitude_um - 3.0) < 0.6  # "an average amplitude of about 3 um"


def test_case4_single_knife_once_per_two_revolutions():
    # section 5.2.1 case 4: one knife, 100 mm/s, 3000 rpm, 10 revolutions.  One knife samples
    # b(t) once per revolution, so 1/2 per revolution is at the Nyquist rate: the marks show
    # 3 |cos(phase)| = 2.12 um at psi = -pi/2 (phase -pi/4 at the lowest point).
    surface, x, z = _profile(1, 75, 100, 3000, 3.0, 0.5, -math.pi / 2, 10)
    d = D.diagnose(x, z, 1, 3000, 100, 75)
    assert d.vibration_class == "once_per_two_revs"
    assert abs(d.per_rev - 0.5) < 0.08
    assert abs(d.amplitude_um - 3 * math.cos(math.pi / 4)) < 0.3
    assert any("no competitive network for 1 knives" in n for n in d.notes)


@pytest.mark.parametrize("feed_mm_s", [600.0, 200.0])
@pytest.mark.parametrize("psi", [-math.pi / 2, 0.0, math.pi / 4, 2.0])
def test_section_5_3_thirteen_um_once_per_rev_on_four_knives(thesis_tables, feed_mm_s, psi):
    s = thesis_tables["section_5_3_fourier_failure"]
    surface, x, z = _profile(s["knives"], s["radius_mm"], feed_mm_s, s["rpm"], s["vib_um"],
                             s["vib_per_rev"], psi, 5, noise_um=0.2, seed=3)
    d = D.diagnose(x, z, 4, s["rpm"], feed_mm_s, s["radius_mm"])
    assert d.vibration_class == "once_per_rev"
    assert abs(d.per_rev - 1.0) < 0.2
    if feed_mm_s == 600.0 or psi == -math.pi / 2:
        # 3 mm pitch: enough marks stay for the minima fit; 1 mm pitch at the README's phase (planer-surface's
        # default): the lower-envelope fit of the whole profile
        assert abs(d.amplitude_um - 13.0) < 0.2 * 13.0
    else:  # 1 mm pitch, other phases: the passes cut away only bound the envelope fit from below
        assert 0.6 * 13.0 < d.amplitude_um < 1.2 * 13.0  # measured 9.1-13.0 um
        assert any("lower-envelope fit" in n and "bound it from below" in n for n in d.notes)


def test_section_5_3_readme_case_within_20_percent_and_the_imf_alone_is_not(thesis_tables):
    """The README's section 5.3 case (planer-surface --revs 3 --vib-um 13 --vib-per-rev 1, 200 mm/s, then
    planer-diagnose): one knife leaves marks; the IMF's half peak-to-peak sees only the crests left."""
    s = thesis_tables["section_5_3_fourier_failure"]
    _, x, z = _profile(4, s["radius_mm"], 200.0, s["rpm"], s["vib_um"], 1.0, -math.pi / 2, revs=3)
    d = D.diagnose(x, z, 4, s["rpm"], 200.0, s["radius_mm"])
    assert d.vibration_class == "once_per_rev"
    assert abs(d.amplitude_um - 13.0) < 0.2 * 13.0
    imf_um = max(amp for rate, _, amp in d.analysis.imf_rates if math.isfinite(rate) and rate < 2.4)
    assert imf_um < 0.8 * 13.0  # what the diagnosis reported before the envelope fit
    no_radius = D.diagnose(x, z, 4, s["rpm"], 200.0)   # without the radius there is no envelope to fit
    assert any("no radius for the lower-envelope fit" in n for n in no_radius.notes)


def test_section_5_3_geometry_what_vanishes(thesis_tables):
    # The thesis says 600 mm/s gives a three-knife finish; the kinematics keep all four there
    # (thesis-tables.json note).  At 200 mm/s (1 mm pitch) knife 1's passes vanish and knives 2
    # and 4 leave only slivers on knife 3's flanks: one knife leaves marks of its own.
    s = thesis_tables["section_5_3_fourier_failure"]
    at600, *_ = _profile(4, 75, 600, 3000, 13.0, 1.0, -math.pi / 2, 5)
    at200, *_ = _profile(4, 75, 200, 3000, 13.0, 1.0, -math.pi / 2, 5)
    assert len(at600.visible_knives) == 4
    assert {m.knife for m in at200.marks} == {1, 2, 3}  # 0-based: thesis knives 2, 3, 4
    assert at200.visible_knives == (2,)  # 0-based: thesis knife 3
    assert "three-knife" in s["note"]


@pytest.mark.parametrize("feed_mm_s,vib_um,noise_um", [(600, 13.0, 0.0), (200, 13.0, 0.0), (200, 13.0, 0.2),
                                                       (200, 4.0, 0.0), (200, 0.0, 0.0)])
def test_the_diagnosis_counts_the_knives_the_surface_shows(feed_mm_s, vib_um, noise_um):
    # One definition (planer_tools.surface_stats.has_own_trough): the simulator's visible knives and the
    # diagnosis' count of knives leaving marks agree on the same profile, slivers and all.
    surface, x, z = _profile(4, 75, feed_mm_s, 3000, vib_um, 1.0, -math.pi / 2, 5, noise_um=noise_um, seed=3)
    d = D.diagnose(x, z, 4, 3000, feed_mm_s, 75)
    assert d.to_json_dict()["knives_leaving_marks"] == len(surface.visible_knives)
    visible = len(surface.visible_knives)
    assert any(f"only {visible} of 4 knives" in n for n in d.notes) == (visible < 4)


def test_imbalance_positions_change_the_pattern_not_the_diagnosis():
    # Figure 5.9/5.10: 4 um once per revolution, different imbalance positions
    spectra, classes = [], []
    for psi in (-math.pi / 2, 0.0, 1.0, 2.5):
        _, x, z = _profile(4, 75, 600, 3000, 4.0, 1.0, psi, 5)
        spectra.append(np.abs(np.fft.rfft(z - z.mean()))[:30])
        d = D.diagnose(x, z, 4, 3000, 600, 75)
        classes.append((d.vibration_class, round(d.per_rev), abs(d.amplitude_um - 4.0) < 0.8))
    assert all(c == ("once_per_rev", 1, True) for c in classes)
    # Figure 5.9 says the frequency components differ; at this 3 mm pitch the ECAT geometry
    # changes the magnitude spectrum by only a few per cent (printed, not asserted).
    print("spectrum change", max(np.abs(s - spectra[0]).max() / spectra[0].max() for s in spectra[1:]))


def test_filter_correlation_with_clean_profile_section_5_5():
    # Figure 5.23/5.24: noisy Table 5.1 profile (3 um once per revolution), 0.1 mm filter
    surface, x, clean = _profile(4, 75, 600, 3000, 3.0, 1.0, -math.pi / 2, 5, spacing=0.005)
    noisy = clean + np.random.default_rng(5).normal(0, 2.0, clean.size)
    fx, fz = gaussian_filter(x, noisy, 0.1)
    keep = slice((x.size - fx.size) // 2, (x.size - fx.size) // 2 + fx.size)
    r_filtered = np.corrcoef(fz, clean[keep])[0, 1]
    r_noisy = np.corrcoef(noisy, clean)[0, 1]
    print(f"correlation with the clean profile: noisy {r_noisy:.3f}, filtered {r_filtered:.3f}")
    assert r_filtered >= 0.97
    assert r_noisy < 0.95  # the noise matters: the filter is doing the work


def test_runouts_table_3_2(thesis_tables):
    t = thesis_tables["table_3_2"]["params"]
    params = ecat.CuttingParams(tuple(t["radii_mm"]), t["feed_mm_s"], t["rpm"])
    surface = ecat.simulate_surface(params, revs=4)
    x, z = ecat.resample_uniform(surface, 0.01, exact=False)
    d = D.diagnose(x, z, 6, t["rpm"], t["feed_mm_s"], 70.0)
    # slot 0 = the knife of the first mark diagnose found
    x0 = d.analysis.marks.x_mm[0]
    first = int(surface.marks.knife[np.argmin(np.abs(surface.marks.x_mm - x0))])
    expected = np.roll([0, 0, 3, 0, 2, 0], -first)
    assert np.allclose(d.runouts_um, expected, atol=0.15)
    assert np.allclose(d.runouts_from_widths_um, expected, atol=0.4)
    assert d.vibration_class in ("none", "once_per_rev", "twice_per_rev")


@pytest.mark.parametrize("per_rev, expected", [(1.0, "once_per_rev"), (0.5, "once_per_two_revs")])
def test_ten_knives_are_separated_by_the_emd_rate_and_say_so(per_rev, expected):
    """Tables 5.8-5.9: on ten knives the PCA coefficients of once per revolution and once per two
    revolutions nearly coincide; the diagnosis still separates them (EMD rate) and its notes say which
    input could not."""
    _, x, z = _profile(10, 75.0, 1000.0, 3000.0, vib_um=5.0, per_rev=per_rev, revs=6, noise_um=0.05)
    d = D.diagnose(x, z, 10, 3000.0, 1000.0, 75.0)
    assert d.vibration_class == expected
    assert d.per_rev == pytest.approx(per_rev, rel=0.25)
    assert d.amplitude_um == pytest.approx(5.0, rel=0.2)
    assert any("10 knives" in n and "Tables 5.8-5.9" in n for n in d.notes)
