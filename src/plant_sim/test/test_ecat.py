"""ECAT / CAT simulator against the thesis (chapter 3, sections 5.3 and 8.3) and first principles.

Thesis figures are read from the packaged tables (planer_tools.thesis_reference); the code computes everything
from the cutting parameters.  Where the thesis contradicts its own parameters (Tables 3.3 and
3.5) the tests pin what the exact geometry gives and check it against independent closed forms
(``docs/thesis-errata.md``).
"""
import math

import numpy as np
import pytest

from planer_tools.thesis_reference import load_tables
from plant_sim.ecat import CuttingParams, ideal_height_um, pitch_mm, simulate_surface

pytestmark = pytest.mark.unit

WIDTH_TOL_MM = 0.01
HEIGHT_TOL_UM = 0.15


TABLES = load_tables()


def _params(entry, **override):
    p = dict(entry["params"], **override)
    return CuttingParams(tuple(p["radii_mm"]), p["feed_mm_s"], p["rpm"], p.get("vib_um", 0.0),
                         p.get("vib_per_rev", 1.0), p.get("psi_rad", -math.pi / 2))


def _per_knife(surface, knives):
    """Every mark's (width, height) grouped by knife (0-based)."""
    out = {k: [] for k in range(knives)}
    for m in surface.marks:
        out[int(m.knife)].append((m.width_mm, m.height_um))
    return out


def _circle_cusps(radii, pitch, heights_mm):
    """Independent CAT oracle: lower intersections of consecutive arcs of one repeating pattern.

    Arc k: centre (k * pitch, heights[k] + R_k), radius R_k; all knives assumed visible.
    Returns widths and heights (mean-of-cusps convention) of marks 1..len-2.
    """
    centres = [(k * pitch, h + r) for k, (r, h) in enumerate(zip(radii, heights_mm))]
    cusps = []
    for (x1, y1), r1, (x2, y2), r2 in zip(centres, radii, centres[1:], radii[1:]):
        d = math.hypot(x2 - x1, y2 - y1)
        a = (d * d + r1 * r1 - r2 * r2) / (2 * d)
        h = math.sqrt(r1 * r1 - a * a)
        ex, ey = (x2 - x1) / d, (y2 - y1) / d
        # Of the two intersections take the lower one.
        px, py = x1 + a * ex, y1 + a * ey
        cands = [(px + h * ey, py - h * ex), (px - h * ey, py + h * ex)]
        cusps.append(min(cands, key=lambda c: c[1]))
    widths, heights = [], []
    for k in range(1, len(radii) - 1):
        (xl, yl), (xr, yr) = cusps[k - 1], cusps[k]
        bottom = heights_mm[k]
        widths.append(xr - xl)
        heights.append((0.5 * (yl + yr) - bottom) * 1e3)
    return widths, heights


def _cat_oracle(params, revs):
    """Marks of passes 0 .. N*revs-1, each bounded by its neighbours (one pass either side)."""
    n = params.knives
    gamma = 2 * math.pi / n
    radii, heights = [], []
    for k in range(-1, n * revs + 1):
        # Rectangular-wave centre height (Fig. 3.4) sampled when knife k points down; eq. 3.8
        # for one oscillation per revolution at psi = -pi/2.
        phase = k * gamma * params.vib_per_rev + params.psi_rad + math.pi * params.vib_per_rev / 2
        radii.append(params.radii_mm[k % n])
        heights.append(params.vib_um * 1e-3 * math.cos(phase) - radii[-1])
    return _circle_cusps(radii, pitch_mm(params), heights)


# --- eq. 3.1 and 3.2 -------------------------------------------------------------------------

@pytest.mark.parametrize("knives,feed,rpm,expected", [(6, 768, 4800, 1.6), (4, 600, 3000, 3.0),
                                                      (2, 240, 2400, 3.0), (1, 100, 3000, 2.0)])
def test_pitch_is_feed_over_knife_passing_rate(knives, feed, rpm, expected):
    params = CuttingParams((70.0,) * knives, feed, rpm)
    assert pitch_mm(params) == pytest.approx(expected, rel=1e-12)  # eq. 3.1
    for model in ("cat", "ecat"):
        widths = [m.width_mm for m in simulate_surface(params, model=model, revs=4).marks]
        assert widths and np.allclose(widths, expected, atol=1e-9)


@pytest.mark.parametrize("radius,knives,feed,rpm", [(70, 6, 768, 4800), (75, 4, 600, 3000),
                                                    (60, 2, 240, 2400), (120, 10, 1500, 6000)])
def test_cat_height_equals_eq_3_2(radius, knives, feed, rpm):
    params = CuttingParams((float(radius),) * knives, feed, rpm)
    p = pitch_mm(params)
    expected = (radius - math.sqrt(radius ** 2 - p * p / 4)) * 1e3  # eq. 3.2
    assert ideal_height_um(params) == pytest.approx(expected, rel=1e-9)
    heights = [m.height_um for m in simulate_surface(params, model="cat", revs=3).marks]
    assert heights and np.allclose(heights, expected, rtol=1e-9)


@pytest.mark.parametrize("params", [
    CuttingParams((70.0,) * 6, 768, 4800),  # Table 3.1
    CuttingParams((75.0,) * 4, 600, 3000),  # Table 5.1
    CuttingParams((60.0,) * 4, 300, 3000),  # Table 3.4 without vibration
])
def test_ecat_heights_are_2_to_5_percent_below_cat(params):
    cat = simulate_surface(params, model="cat", revs=3).marks.height_um
    ecat = simulate_surface(params, model="ecat", revs=3).marks.height_um
    drop = 1 - ecat / cat
    assert np.all((drop > 0.02) & (drop < 0.05)), drop  # section 3.2 (Hynek 2004)
    # Why: the trochoid's curvature radius at the bottom is R (1 + v_f / (omega R))^2.
    r = float(np.mean(params.radii_mm))
    ratio = (1 + params.feed_mm_s / (2 * math.pi * params.rpm / 60 * r)) ** -2
    assert np.allclose(ecat / cat, ratio, rtol=0.003)


def test_ecat_heights_below_cat_on_average_with_proud_knives():
    """Table 3.2: per mark the drop spreads (3-6 %, the thesis too: 6.3->6.1, 3.5->3.3 um)."""
    params = CuttingParams((70, 70, 70.003, 70, 70.002, 70), 768, 4800)
    cat = simulate_surface(params, model="cat", revs=3).marks.height_um
    ecat = simulate_surface(params, model="ecat", revs=3).marks.height_um
    assert np.all(ecat < cat)
    assert 0.02 < 1 - ecat.mean() / cat.mean() < 0.05


# --- Tables 3.1 - 3.5 ------------------------------------------------------------------------

@pytest.mark.parametrize("table", ["table_3_1", "table_3_2", "table_3_4"])
@pytest.mark.parametrize("model", ["cat", "ecat"])
def test_thesis_tables_reproduce(table, model):
    entry = TABLES[table]
    params = _params(entry)
    surface = simulate_surface(params, model=model, revs=entry["params"].get("revs", 3))
    expected_w = entry[model]["width_mm"]
    expected_h = entry[model]["height_um"]
    marks = _per_knife(surface, params.knives)
    for knife, rows in marks.items():
        assert rows, f"knife {knife} left no complete mark"
        for width, height in rows:
            assert width == pytest.approx(expected_w[knife], abs=WIDTH_TOL_MM), knife
            assert height == pytest.approx(expected_h[knife], abs=HEIGHT_TOL_UM), knife


def test_table_3_3_exact_geometry_not_the_printed_figures():
    """Table 3.3 (two knives, 3 um once per revolution) is not what its parameters give.

    Exact arcs: knife 1 (cutterhead high) 0.90 mm / 1.35 um and knife 2 2.10 mm / 7.35 um (CAT),
    0.892 / 2.108 mm and 1.31 / 7.31 um (ECAT).  The thesis prints 0.94 / 2.06 mm and
    1.6 / 7.6 um: its heights differ by the 6 um the vibration requires, but both are 0.25 um
    high and the widths 0.04 mm off, which no change of psi or convention explains.
    """
    entry = TABLES["table_3_3"]
    params = _params(entry)
    cat = _per_knife(simulate_surface(params, model="cat", revs=3), 2)
    ecat = _per_knife(simulate_surface(params, model="ecat", revs=3), 2)
    assert [round(cat[k][0][0], 3) for k in (0, 1)] == [0.900, 2.100]
    assert [round(cat[k][0][1], 2) for k in (0, 1)] == [1.35, 7.35]
    assert [w for w, _ in ecat[0]] == pytest.approx([0.892] * len(ecat[0]), abs=0.001)
    assert [w for w, _ in ecat[1]] == pytest.approx([2.108] * len(ecat[1]), abs=0.001)
    assert [h for _, h in ecat[0]] == pytest.approx([1.31] * len(ecat[0]), abs=0.01)
    assert [h for _, h in ecat[1]] == pytest.approx([7.31] * len(ecat[1]), abs=0.01)
    # ... and that is not the printed table (so this test notices if the model drifts to it).
    printed = entry["ecat"]["width_mm"]
    assert abs(ecat[0][0][0] - printed[0]) > 0.03


def test_table_3_3_cat_matches_independent_circle_oracle():
    params = _params(TABLES["table_3_3"])
    surface = simulate_surface(params, model="cat", revs=3)
    widths, heights = _cat_oracle(params, 3)
    assert [m.width_mm for m in surface.marks] == pytest.approx(widths, abs=1e-9)
    assert [m.height_um for m in surface.marks] == pytest.approx(heights, abs=1e-6)


def test_table_3_5_stated_parameters_give_other_marks():
    """Table 3.5: the stated twice-per-revolution vibration does not give the printed marks.

    With the stated parameters (3 um, 2/rev, psi = -pi/2) the exact arcs give knife widths of
    about 1.25, 1.79, 0.71, 1.60, 1.54, 0.91 mm; no psi brings them near the table.  The test
    pins the geometry to the independent circle oracle and records the mismatch.
    """
    entry = TABLES["table_3_5"]
    params = _params(entry)
    surface = simulate_surface(params, model="cat", revs=3)
    widths, heights = _cat_oracle(params, 3)
    assert [m.width_mm for m in surface.marks] == pytest.approx(widths, abs=1e-9)
    assert [m.height_um for m in surface.marks] == pytest.approx(heights, abs=1e-6)
    first_rev = {int(m.knife): m.width_mm for m in surface.marks if m.revolution == 1}
    assert [round(first_rev[k], 2) for k in range(6)] == [1.25, 1.79, 0.71, 1.60, 1.54, 0.91]
    printed = entry["cat"]["width_mm"]
    assert max(abs(first_rev[k] - printed[k]) for k in range(6)) > 0.4


@pytest.mark.parametrize("model", ["cat", "ecat"])
def test_table_3_5_figures_follow_from_once_per_revolution(model):
    """Table 3.5's figures are what ONCE-per-revolution vibration gives (all else as stated).

    Evidently the table was computed with d_rev = 1, not the 2 of the text: then every knife
    reproduces within the tolerances of Tables 3.1-3.4.
    """
    entry = TABLES["table_3_5"]
    surface = simulate_surface(_params(entry, vib_per_rev=1), model=model, revs=3)
    for knife, rows in _per_knife(surface, 6).items():
        assert rows
        for width, height in rows:
            assert width == pytest.approx(entry[model]["width_mm"][knife], abs=WIDTH_TOL_MM)
            assert height == pytest.approx(entry[model]["height_um"][knife], abs=HEIGHT_TOL_UM)


# --- hidden knives: section 5.3 and section 8.3 -----------------------------------------------

@pytest.mark.parametrize("model", ["cat", "ecat"])
def test_13um_once_per_rev_wipes_one_knife_at_1mm_pitch(model):
    e = TABLES["section_5_3_fourier_failure"]
    params = CuttingParams((e["radius_mm"],) * e["knives"], 200.0, e["rpm"], e["vib_um"],
                           e["vib_per_rev"])
    assert pitch_mm(params) == pytest.approx(1.0)
    surface = simulate_surface(params, model=model, revs=5)
    assert {m.knife for m in surface.marks} == {1, 2, 3}  # 0-based; thesis knife 1 cuts at the cutterhead's highest
    assert surface.visible_knives == (2,)  # thesis knives 2 and 4 leave slivers on knife 3's flanks
    # Three marks per revolution that still tile one revolution's travel (4 mm).
    per_rev = [m.width_mm for m in surface.marks if m.revolution == 2]
    assert len(per_rev) == 3 and sum(per_rev) == pytest.approx(4.0, abs=0.05)


@pytest.mark.parametrize("model", ["cat", "ecat"])
def test_13um_keeps_all_four_knives_at_table_5_1_pitch(model):
    """Section 5.3 says Table 5.1's 3 mm pitch gives a three-knife finish; kinematics keep four."""
    e = TABLES["table_5_1_emd"]
    vib = TABLES["section_5_3_fourier_failure"]
    params = CuttingParams((e["radius_mm"],) * e["knives"], e["feed_mm_s"], e["rpm"],
                           vib["vib_um"], vib["vib_per_rev"])
    assert pitch_mm(params) == pytest.approx(3.0)
    surface = simulate_surface(params, model=model, revs=5)
    assert surface.visible_knives == (0, 1, 2, 3)
    assert len(surface.marks) == 4 * 5  # "5 x 4 = 20 cuttermarks" (section 5.2.1)


def _two_knife_params(rpm, feed):
    e = TABLES["table_8_6_two_knife"]
    # Table 8.6: knife 2 has the +70 um static run-out, so it is the proud (longer) knife; the
    # front-ring compensation moved knife 1 (the shorter) down, -18 um, and knife 2 up.
    assert e["runouts_um"] == [0, 70] and e["front_ring_pulses_um"] == [-18, 18]
    radius = e["diameter_mm"] / 2
    return CuttingParams(tuple(radius + r * 1e-3 for r in e["runouts_um"]), feed, rpm)


@pytest.mark.parametrize("model", ["cat", "ecat"])
def test_70um_runout_leaves_practically_single_knife_finish(model):
    params = _two_knife_params(2400, 240)
    assert params.radii_mm == pytest.approx((60.000, 60.070))
    assert pitch_mm(params) == pytest.approx(3.0)
    surface = simulate_surface(params, model=model, revs=4)
    short = [m for m in surface.marks if m.knife == 0]
    proud = [m for m in surface.marks if m.knife == 1]
    assert short and proud
    assert all(m.width_mm < 0.2 and m.height_um < 0.1 for m in short)
    assert all(m.width_mm > 5.8 for m in proud)
    # Proud + short mark = one revolution's travel: a 6 mm single-knife pitch.
    assert proud[0].width_mm + short[0].width_mm == pytest.approx(6.0, abs=1e-9)


def test_70um_runout_at_5mm_pitch_still_two_knives():
    """Section 8.3, experiment 1: the 5 mm pitch was chosen so both knives still mark."""
    surface = simulate_surface(_two_knife_params(1200, 200), revs=4)
    assert surface.visible_knives == (0, 1)
    assert min(m.width_mm for m in surface.marks) > 3.0
