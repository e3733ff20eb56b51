"""Level rules of dps_pipeline, defect_classifier, runout_corrector and runout_reference (no ROS)."""
from planer_tools import diagnostics as diag
import pytest

pytestmark = pytest.mark.unit


def _pipe(**kw):
    base = dict(window_s=1.0, frames=30, lost=0, skipped=0, pairs=29, busy_s=0.2, since_frame_s=0.03)
    return diag.PipelineWindow(**{**base, **kw})


def test_throughput_and_busy_problems():
    assert diag.throughput_problem(90, 100, "x") is None                 # within 10 %
    assert diag.throughput_problem(89, 100, "x") == "x: 89 of 100"
    assert diag.throughput_problem(89, 100, "x", slack=1) is None
    assert diag.throughput_problem(0, 0, "x") is None
    assert diag.busy_problem(0.9, 1.0) is None
    assert "falling behind" in diag.busy_problem(0.95, 1.0)


def test_pipeline_keeping_up_is_ok_and_the_first_frame_of_a_run_is_no_problem():
    level, message = diag.pipeline_level(_pipe())
    assert level == diag.OK and "30.0 of 30.0 frames/s used" in message
    assert diag.pipeline_level(_pipe(skipped=1))[0] == diag.OK             # the partnerless first frame
    assert diag.pipeline_level(_pipe(since_frame_s=None, frames=0, pairs=0)) == (diag.OK, "waiting for frames")


def test_pipeline_lost_skipped_or_busy_warns():
    level, message = diag.pipeline_level(_pipe(frames=20, lost=10))
    assert level == diag.WARN and "10 frames lost" in message and "20 of 30" in message
    level, message = diag.pipeline_level(_pipe(skipped=5, last_skip="frame_index 7 saturated: x"))
    assert level == diag.WARN and "25 of 30" in message and "saturated" in message
    assert "falling behind" in diag.pipeline_level(_pipe(busy_s=0.99))[1]


def test_pipeline_every_frame_skipped_is_error_and_silence_after_frames_is_stale():
    level, message = diag.pipeline_level(_pipe(frames=4, skipped=4, pairs=0, last_skip="wrong_type: y"))
    assert level == diag.ERROR and "wrong_type" in message
    assert diag.pipeline_level(_pipe(frames=1, skipped=1, pairs=0))[0] == diag.OK     # one frame: not yet
    level, message = diag.pipeline_level(_pipe(frames=0, pairs=0, since_frame_s=4.0))
    assert level == diag.STALE and "4.0 s" in message
    assert diag.pipeline_level(_pipe(frames=0, pairs=0, since_frame_s=2.0))[0] == diag.OK


def test_classifier_levels():
    ok = diag.ClassifierWindow(received=3, classified=3, duty=0.5)
    assert diag.classifier_level(ok)[0] == diag.OK
    level, message = diag.classifier_level(diag.ClassifierWindow(received=3, classified=2, skipped=1,
                                                                 last_skip="too short"))
    assert level == diag.WARN and "2 of 3" in message and "too short" in message
    assert "falling behind" in diag.classifier_level(diag.ClassifierWindow(received=1, classified=1,
                                                                           duty=0.97))[1]
    assert diag.classifier_level(diag.ClassifierWindow(duty=0.97))[0] == diag.OK        # none arriving
    level, message = diag.classifier_level(diag.ClassifierWindow(model_problem="/x.json: No such file"))
    assert level == diag.ERROR and "/x.json" in message


def test_diverging():
    assert diag.diverging([1.0, 2.0, 3.0])
    assert not diag.diverging([1.0, 3.0, 2.0])
    assert not diag.diverging([2.0, 3.0])                         # too few passes to tell
    assert not diag.diverging([0.01, 0.02, 0.03], converged_um=0.1)
    assert diag.diverging([9.0, 1.0, 2.0, 3.0])                   # the last three count


def test_corrector_levels():
    w = diag.CorrectorWindow(phase="collecting", qualities=4, has_reference=True, estimates_um=(5.0, 2.0, 1.0))
    assert diag.corrector_level(w)[0] == diag.OK
    level, message = diag.corrector_level(diag.CorrectorWindow(phase="collecting", has_reference=True,
                                                               estimates_um=(1.0, 2.0, 4.0)))
    assert level == diag.ERROR and "diverging" in message and "4.00" in message
    level, message = diag.corrector_level(diag.CorrectorWindow(phase="no_reference", references_ignored=1,
                                                               last_reason="reference ignored: 3 run-outs"))
    assert level == diag.ERROR and "3 run-outs" in message
    for field in ("references_ignored", "qualities_ignored", "estimates_failed", "refused"):
        w = diag.CorrectorWindow(phase="collecting", has_reference=True, **{field: 1})
        assert diag.corrector_level(w)[0] == diag.WARN, field


def test_reference_levels():
    assert diag.reference_level(diag.ReferenceWindow(revision=3, published=1))[0] == diag.OK
    level, message = diag.reference_level(diag.ReferenceWindow(revision=3, refusal="non-finite run-out"))
    assert level == diag.WARN and "revision 3 stays" in message and "non-finite" in message


def test_duty_is_the_busy_fraction_over_the_recent_profiles():
    assert diag.duty([], []) == 0.0 and diag.duty([5.0], [3.0]) == 0.0      # one profile: nothing to judge
    assert diag.duty([0.0, 10.0], [3.0, 3.0]) == 0.3                        # every 10 s, 3 s each
    assert diag.duty([0.0, 3.0, 6.0], [3.0, 3.0, 3.0]) == 1.0               # each waited: a backlog
