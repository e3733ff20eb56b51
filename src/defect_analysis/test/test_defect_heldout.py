"""Held-out synthetic accuracy (seeds other than the packaged model's seed 1).

Noise: Gaussian roughness of 10 % of the ideal mark height on every 0.01 mm sample (as in
Figure 5.23); diagnose() applies the 0.1 mm Gaussian filter itself.  Truth is what the marks
can show (training.observable_class: the simulated vibration folded by sampling at N lowest
points per revolution, its amplitude fitted through the simulator's exact lowest points):
e.g. twice per revolution on three knives is scored as once per revolution.  Records whose
visible amplitude is between 0.25 and 1 um are neither clearly present nor absent and are
counted but not scored.
"""
import math

import numpy as np
import pytest

from defect_analysis import diagnosis as D
from defect_analysis import training as T

HELDOUT_SEED = 20240
KNIVES = tuple(range(2, 9))
PER_CELL = 8  # records per (knife count, class)
NOISE_FRACTION = 0.10
ORDER = ("none", "once_per_rev", "twice_per_rev", "once_per_two_revs")


def _records():
    rng = np.random.default_rng(HELDOUT_SEED)
    out = []
    for n in KNIVES:
        for c in ORDER:
            for _ in range(PER_CELL):
                rec = T.draw_record(rng, n, c)
                ideal_um = (rec.feed_mm_s * 60 / (n * rec.rpm)) ** 2 / (8 * rec.radius_mm) * 1e3
                out.append(T.Record(**{**rec.__dict__, "noise_um": NOISE_FRACTION * ideal_um}))
    return out


@pytest.fixture(scope="module")
def results():
    model = D.load_model()
    rows = []
    for rec in _records():
        surface = T.simulate_record(rec)
        label, rate, amp = T.observable_class(rec, surface)
        x, z = T.record_profile(rec, surface=surface)
        d = D.diagnose(x, z, rec.knives, rec.rpm, rec.feed_mm_s, rec.radius_mm, model=model)
        rows.append((rec, label, rate, amp, d))
    return rows


def _scored(rows):
    return [r for r in rows if not (0.25 <= r[3] < 1.0)]


def test_class_accuracy_and_confusion_per_knife_count(results):
    scored = _scored(results)
    skipped = len(results) - len(scored)
    lines = [f"held-out: {len(scored)} scored, {skipped} borderline (0.25-1 um visible) not scored"]
    total_ok = 0
    for n in KNIVES:
        mine = [r for r in scored if r[0].knives == n]
        matrix = np.zeros((4, 4), int)
        for rec, label, _, _, d in mine:
            matrix[ORDER.index(label), ORDER.index(d.vibration_class)] += 1
        ok = int(np.trace(matrix))
        total_ok += ok
        lines.append(f"{n} knives: {ok}/{len(mine)} rows=truth cols=diagnosed {ORDER}")
        lines.extend("   " + " ".join(f"{v:3d}" for v in row) for row in matrix)
        assert ok / len(mine) >= 0.90, "\n".join(lines)
    accuracy = total_ok / len(scored)
    lines.append(f"overall class accuracy {accuracy:.3f}")
    print("\n".join(lines))
    assert accuracy >= 0.95, "\n".join(lines)


def test_oscillations_per_rev_and_amplitude(results):
    vib = [r for r in _scored(results) if r[1] != "none"]
    rate_ok = [math.isfinite(d.per_rev) and abs(d.per_rev - rate) <= 0.25 * rate
               for _, _, rate, _, d in vib]
    amp_ok = [abs(d.amplitude_um - amp) <= 0.2 * amp for _, _, _, amp, d in vib]
    print(f"per-rev correct {np.mean(rate_ok):.3f}, amplitude within 20 % {np.mean(amp_ok):.3f} "
          f"of {len(vib)} vibration records")
    assert np.mean(rate_ok) >= 0.95
    assert np.mean(amp_ok) >= 0.95


def test_aliased_cases_follow_the_sampling_theorem(results):
    """Twice per revolution: invisible on two knives, once per revolution on three."""
    two = [r for r in results if r[0].knives == 2 and r[0].nominal_class == "twice_per_rev"]
    three = [r for r in results if r[0].knives == 3 and r[0].nominal_class == "twice_per_rev"]
    assert two and three
    assert all(label == "none" for _, label, *_ in two)
    assert sum(d.vibration_class == "none" for *_, d in two) >= len(two) - 1
    assert sum(d.vibration_class == "once_per_rev" for *_, d in three) >= len(three) - 1
    assert all(any("cannot be separated" in n for n in d.notes) for *_, d in three)
