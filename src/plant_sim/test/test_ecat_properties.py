"""Property tests over random cutting conditions (hypothesis)."""
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planer_tools.surface_stats import MIN_MARK_DEPTH_UM
from plant_sim.dense_reference import dense_surface, thesis_paths
from plant_sim.ecat import CuttingParams, simulate_surface
import pytest

pytestmark = pytest.mark.unit


@st.composite
def conditions(draw, max_knives=8, max_pitch=6.0, max_revs=4):
    knives = draw(st.integers(1, max_knives))
    radius = draw(st.floats(40.0, 120.0))
    runouts_um = draw(st.lists(st.floats(0.0, 60.0), min_size=knives, max_size=knives))
    rpm = draw(st.floats(1500.0, 9000.0))
    pitch = draw(st.floats(0.3, max_pitch))
    vib = draw(st.one_of(st.just(0.0), st.floats(0.0, 20.0)))
    per_rev = draw(st.sampled_from([1.0, 2.0, 3.0, 0.5, 1.5, 1 / 3]))
    psi = draw(st.floats(-math.pi, math.pi))
    params = CuttingParams(tuple(radius + r * 1e-3 for r in runouts_um),
                           pitch * knives * rpm / 60, rpm, vib, per_rev, psi)
    revs = draw(st.integers(1, max_revs))
    model = draw(st.sampled_from(["cat", "ecat"]))
    return params, revs, model


@pytest.mark.scenario
@settings(max_examples=300, deadline=None)
@given(conditions())
def test_marks_tile_the_covered_length_without_overlap(case):
    params, revs, model = case
    surface = simulate_surface(params, model=model, revs=revs)
    marks = surface.marks
    if not marks:  # e.g. one proud knife leaves only the two unbounded end passes
        assert surface.x_mm.size == 0
        return
    covered = marks[-1].right_mm - marks[0].left_mm
    assert math.isclose(sum(m.width_mm for m in marks), covered, rel_tol=1e-9, abs_tol=1e-9)
    for m in marks:
        assert m.width_mm > 0 and m.left_mm <= m.x_mm <= m.right_mm
        assert m.height_um >= 0 and m.bottom_um >= 0
        assert m.left_um >= m.bottom_um and m.right_um >= m.bottom_um
    for a, b in zip(marks, marks[1:]):
        assert a.right_mm <= b.left_mm  # no overlap (equal: they share the cusp)
    assert np.all(surface.height_um >= 0) and np.all(np.diff(surface.x_mm) > 0)
    own = {m.knife for m in marks if min(m.left_um, m.right_um) - m.bottom_um >= MIN_MARK_DEPTH_UM}
    assert list(surface.visible_knives) == sorted(own)  # slivers and shallow troughs are not marks
    assert all(0 <= m.knife < params.knives and 0 <= m.revolution < revs for m in marks)


@pytest.mark.scenario
@settings(max_examples=150, deadline=None)
@given(conditions(), st.floats(0.2, 1.0))
def test_depth_of_cut_caps_heights_and_leaves_flat_lands(case, fraction):
    params, revs, model = case
    free = simulate_surface(params, model=model, revs=revs)
    if not free.marks:
        return
    doc = fraction * free.height_um.max()
    cut = simulate_surface(CuttingParams(**{**params.__dict__, "depth_of_cut_um": doc}),
                           model=model, revs=revs)
    assert cut.height_um.max() <= doc + 1e-9
    assert cut.x_mm[0] == free.x_mm[0] and cut.x_mm[-1] == free.x_mm[-1]
    for m in cut.marks:
        assert m.left_um <= doc + 1e-9 and m.right_um <= doc + 1e-9 and m.height_um >= 0
    widths = sum(m.width_mm for m in cut.marks)
    lands = sum(b.left_mm - a.right_mm for a, b in zip(cut.marks, cut.marks[1:]))
    assert all(b.left_mm >= a.right_mm for a, b in zip(cut.marks, cut.marks[1:]))
    if cut.marks:
        ends = (cut.marks[0].left_mm - cut.x_mm[0]) + (cut.x_mm[-1] - cut.marks[-1].right_mm)
        assert math.isclose(widths + lands + ends, cut.x_mm[-1] - cut.x_mm[0], abs_tol=1e-9)
    assert set(cut.visible_knives) <= set(free.visible_knives)


@pytest.mark.scenario
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(conditions(max_knives=4, max_pitch=3.0, max_revs=3))
def test_exact_surface_is_the_lowest_of_all_knife_paths(case):
    """Against the independent brute force: the profile is the point-wise lowest path."""
    params, revs, model = case
    surface = simulate_surface(params, model=model, revs=revs)
    if not surface.marks:
        return
    pitch = params.feed_mm_s / (params.knives * params.rpm / 60)
    half = min(min(params.radii_mm), 2.5 * params.knives * pitch + 2)
    x, y = thesis_paths(params.radii_mm, params.feed_mm_s, params.rpm, revs, params.vib_um,
                        params.vib_per_rev, params.psi_rad, model, points=20001,
                        half_width_mm=half)
    dense = dense_surface(x, y, 0.002)
    grid = dense.grid_mm[(dense.grid_mm > surface.x_mm[0]) & (dense.grid_mm < surface.x_mm[-1])]
    exact = surface.geometry.heights_um(grid)
    brute = np.interp(grid, dense.grid_mm, dense.height_um)
    # Heights are above different references (the deepest point vs. the largest circle's
    # bottom): the difference must be a constant.
    offset = exact - brute
    assert offset.max() - offset.min() < 2e-3
