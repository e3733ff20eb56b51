"""Surface extraction and the cuttermark convention, checked against a dense brute force.

The oracle (plant_sim.dense_reference) re-derives the knife paths from eq. 3.9 / 3.25 on its own
and takes the lowest path point by point on a fine grid - slow, but independent of the exact
cusp solver and hidden-knife elimination under test.
"""
import math

import numpy as np
import pytest

from plant_sim.dense_reference import dense_marks, dense_surface, thesis_paths
from plant_sim.ecat import CuttingParams, resample_uniform, simulate_surface

pytestmark = pytest.mark.unit

CASES = [
    # radii, feed, rpm, vib_um, per_rev, psi: plain, proud knives, vibration, hidden knives.
    ((75.0,) * 4, 600, 3000, 3, 1, -math.pi / 2),
    ((75.0,) * 4, 200, 3000, 13, 1, -math.pi / 2),  # knife 1 hidden
    ((60.0, 60.07), 240, 2400, 0, 1, 0.0),  # nearly hidden short knife
    ((65, 65.001, 65, 65.003, 65, 65), 468, 3600, 3, 2, 0.3),
    ((70, 70, 70.003, 70, 70.002, 70), 768, 4800, 5, 0.5, 1.0),  # once per two revolutions
    ((75, 75, 74.98, 75), 200, 3000, 0, 1, 0.0),  # short knife 3 hidden between 2 and 4
    ((50.0,), 100, 3000, 4, 3, 0.7),  # single knife, three oscillations per revolution
]


def _dense(case, model, revs):
    radii, feed, rpm, vib, per_rev, psi = case
    half = min(min(radii), 2.5 * len(radii) * feed / (len(radii) * rpm / 60) + 2)
    x, y = thesis_paths(radii, feed, rpm, revs, vib, per_rev, psi, model, points=20001,
                        half_width_mm=half)
    return dense_surface(x, y, 0.0005)


@pytest.mark.parametrize("model", ["cat", "ecat"])
@pytest.mark.parametrize("case", CASES)
def test_marks_match_dense_brute_force(case, model):
    radii, feed, rpm, vib, per_rev, psi = case
    revs = 3
    surface = simulate_surface(CuttingParams(radii, feed, rpm, vib, per_rev, psi), model=model,
                               revs=revs)
    assert surface.marks
    dense = _dense(case, model, revs)
    rows = dense_marks(dense)
    lefts = np.array([row[1] for row in rows])
    n = len(radii)
    for mark in surface.marks:
        pass_index, left, right, low_x, _, height = rows[int(np.argmin(abs(lefts - mark.left_mm)))]
        k = pass_index - n  # the oracle's rows start with the lead-in revolution
        assert (mark.knife, mark.revolution) == (k % n, k // n)
        assert mark.left_mm == pytest.approx(left, abs=2e-4)
        assert mark.right_mm == pytest.approx(right, abs=2e-4)
        assert mark.height_um == pytest.approx(height, abs=2e-3)
        assert mark.x_mm == pytest.approx(low_x, abs=0.05 * mark.width_mm + 1e-3)
    # The exact profile agrees with the brute-force envelope everywhere it spans.
    grid = dense.grid_mm[(dense.grid_mm > surface.x_mm[0]) & (dense.grid_mm < surface.x_mm[-1])]
    exact = surface.geometry.heights_um(grid)
    brute = np.interp(grid, dense.grid_mm, dense.height_um)
    offset = exact - brute  # constant: the two use different height references
    assert offset.max() - offset.min() < 1e-3


def test_hidden_knife_cusp_is_the_intersection_of_its_neighbours():
    """Knife 3 is 20 um short at 1 mm pitch: knives 2 and 4 meet directly over its position."""
    radius = 75.0
    surface = simulate_surface(CuttingParams((radius, radius, radius - 0.02, radius), 200, 3000),
                               model="cat", revs=3)
    assert surface.visible_knives == (0, 1, 3)  # 0-based: thesis knives 1, 2 and 4
    knife2 = next(m for m in surface.marks if m.knife == 1)
    knife4 = next(m for m in surface.marks if m.knife == 3 and m.revolution == knife2.revolution)
    assert knife2.right_mm == knife4.left_mm
    # Equal arcs 2 mm apart meet half-way, R - sqrt(R^2 - 1) above their bottoms.
    assert knife2.right_mm - knife2.x_mm == pytest.approx(1.0, abs=1e-9)
    assert knife2.right_um == pytest.approx((radius - math.sqrt(radius ** 2 - 1.0)) * 1e3, abs=1e-6)
    assert knife2.width_mm == pytest.approx(1.5, abs=1e-9)


@pytest.mark.parametrize("model", ["cat", "ecat"])
def test_height_is_mean_of_the_two_bounding_cusps_above_the_lowest_point(model):
    surface = simulate_surface(CuttingParams((60.0,) * 4, 300, 3000, 4, 1), model=model, revs=4)
    for m in surface.marks:
        assert m.height_um == pytest.approx(0.5 * (m.left_um + m.right_um) - m.bottom_um, abs=1e-9)
        assert m.width_mm == pytest.approx(m.right_mm - m.left_mm, abs=1e-12)
        assert m.left_mm < m.x_mm < m.right_mm
    # Neighbouring marks share their cusp exactly.
    for a, b in zip(surface.marks, surface.marks[1:]):
        assert a.right_mm == b.left_mm and a.right_um == b.left_um
    assert min(m.bottom_um for m in surface.marks) == 0.0


def test_profile_spans_first_to_last_cusp_and_passes_through_cusps():
    surface = simulate_surface(CuttingParams((70, 70, 70.003, 70, 70.002, 70), 768, 4800),
                               revs=2)
    marks = surface.marks
    assert surface.x_mm[0] == marks[0].left_mm and surface.x_mm[-1] == marks[-1].right_mm
    assert np.all(np.diff(surface.x_mm) > 0)
    for m in marks:
        hit = np.flatnonzero(surface.x_mm == m.right_mm)
        assert hit.size == 1 and surface.height_um[hit[0]] == pytest.approx(m.right_um, abs=1e-9)
    assert surface.height_um.min() >= 0.0


@pytest.mark.parametrize("tolerance", [0.1, 0.01, 0.001])
def test_sampled_profile_stays_within_its_tolerance(tolerance):
    params = CuttingParams((60.0, 60.07), 240, 2400)  # 6 mm marks: the hardest to sample
    surface = simulate_surface(params, revs=3, profile_tolerance_um=tolerance)
    x, exact = resample_uniform(surface, 0.002)
    error = np.abs(np.interp(x, surface.x_mm, surface.height_um) - exact).max()
    assert error <= tolerance
    assert error > tolerance / 20  # the sampling is not wastefully fine either


def test_points_per_mark_overrides_tolerance():
    params = CuttingParams((75.0,) * 4, 600, 3000)
    surface = simulate_surface(params, revs=3, points_per_mark=5)
    assert surface.x_mm.size == 1 + 4 * len(surface.marks)
