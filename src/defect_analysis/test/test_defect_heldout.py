"""Held-out synthetic accuracy (seed 20240, not the packaged model's seed 1); the set, the noise
and what counts as truth are described in defect_analysis.heldout."""
import pytest

from defect_analysis import heldout as H

pytestmark = pytest.mark.scenario


@pytest.fixture(scope="module")
def results():
    return H.evaluate(H.heldout_records())


def test_class_accuracy_and_confusion_per_knife_count(results):
    """Slow (the held-out set: 224 records simulated and classified, about 30 s)."""
    report = results.table()
    print(report)
    assert results.knife_counts() == list(range(2, 9))
    assert results.scored() and len(results.scored()) >= 0.95 * len(results.rows)
    for n in results.knife_counts():
        assert results.accuracy(n) >= 0.95, report
        assert results.confusion(n).sum() == sum(r.record.knives == n for r in results.scored())
    assert results.accuracy() >= 0.99, report


def test_calibrated_confidence_is_reliable_out_of_sample(results):
    """Calibration fitted on another seed: in every well-filled bin the fraction right is near its confidence."""
    table = results.reliability()
    print("\n".join(str(r) for r in table))
    assert sum(r["count"] for r in table) == len(results.scored())
    filled = [r for r in table if r["count"] >= 20]
    assert filled
    for r in filled:
        assert abs(r["right_fraction"] - r["mean_confidence"]) <= 0.1, table
    assert all(0.0 <= r.diagnosis.confidence <= 1.0 for r in results.rows)


def test_oscillations_per_rev_and_amplitude(results):
    assert len(results.vibration_rows()) >= 100
    assert results.per_rev_correct() >= 0.95
    assert results.amplitude_within() >= 0.95


def test_summary_is_json_ready_and_the_training_seed_is_refused():
    import json
    small = H.evaluate(H.heldout_records(seed=7, knives=(4,), per_cell=1))
    doc = json.loads(json.dumps(small.summary()))
    assert doc["records"] == 4 and doc["classes"] == list(H.CLASSES)
    assert len(doc["per_knife"]["4"]["confusion_truth_by_diagnosed"]) == 4
    with pytest.raises(ValueError, match="training seed"):
        H.heldout_records(seed=1)


def test_aliased_cases_follow_the_sampling_theorem(results):
    """Twice per revolution: invisible on two knives, once per revolution on three."""
    two = [r for r in results.rows if r.record.knives == 2 and r.record.nominal_class == "twice_per_rev"]
    three = [r for r in results.rows if r.record.knives == 3 and r.record.nominal_class == "twice_per_rev"]
    assert two and three
    assert all(r.truth == "none" for r in two)
    assert sum(r.diagnosis.vibration_class == "none" for r in two) >= len(two) - 1
    assert sum(r.diagnosis.vibration_class == "once_per_rev" for r in three) >= len(three) - 1
    assert all(any("cannot be separated" in n for n in r.diagnosis.notes) for r in three)
