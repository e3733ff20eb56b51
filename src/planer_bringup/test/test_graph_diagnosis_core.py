"""The graph scenarios' diagnosis and true vibration, ROS-free: the stretch's profile, its diagnosis read field by
field, the table log to plant samples, the once-per-revolution amplitude."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from planer_bringup.graph_evaluation import (diagnosis_fields, once_per_rev_um, stretch_diagnosis, stretch_samples,
                                             true_vibration)
from planer_bringup.graph_specs import classifier_parameters, graph_nodes

pytestmark = pytest.mark.unit


class _Msg(SimpleNamespace):
    """A message as rclpy generates it: fields listed by get_fields_and_field_types."""

    def get_fields_and_field_types(self):
        return {k: "" for k in vars(self)}


def _header(sec):
    return _Msg(stamp=_Msg(sec=sec, nanosec=0), frame_id="workpiece")


def _profile(sec, x0_mm, n, spacing_mm=0.1):
    return _Msg(header=_header(sec), start_position_mm=x0_mm, sample_spacing_mm=spacing_mm, heights=[0.0] * n)


def _diagnosis(sec, cls, **extra):
    return _Msg(header=_header(sec), vibration_class=cls, oscillations_per_rev=1.0, amplitude_um=2.5,
                confidence=np.float64(0.75), notes=["a note"], runout_um=np.array([0.0, 1.5]), **extra)


def test_every_field_but_the_header_is_read_also_ones_the_message_gained():
    d = diagnosis_fields(_diagnosis(1, "once_per_rev", probe_amplitude_um=np.float64(3.0), revision=np.uint32(4)))
    assert d == {"class": "once_per_rev", "oscillations_per_rev": 1.0, "amplitude_um": 2.5, "confidence": 0.75,
                 "notes": ["a note"], "runout_um": [0.0, 1.5], "probe_amplitude_um": 3.0, "revision": 4}
    assert type(d["revision"]) is int and type(d["runout_um"][1]) is float


def test_the_stretch_is_diagnosed_from_the_profile_covering_most_of_it():
    profiles = [_profile(1, 0.0, 101), _profile(2, 5.0, 301), _profile(3, 40.0, 101)]   # 0-10, 5-35, 40-50 mm
    diagnoses = [_diagnosis(1, "none"), _diagnosis(2, "once_per_rev"), _diagnosis(3, "twice_per_rev")]
    d = stretch_diagnosis(profiles, diagnoses, 8.0, 30.0)
    assert d["class"] == "once_per_rev" and d["profile_window_mm"] == [5.0, 35.0]
    assert d["stretch_covered"] == pytest.approx(1.0)
    # not yet diagnosed: the best diagnosed one instead; none over the stretch: None
    d = stretch_diagnosis(profiles, [diagnoses[0]], 8.0, 30.0)
    assert d["class"] == "none" and d["stretch_covered"] == pytest.approx(2.0 / 22.0)
    assert stretch_diagnosis(profiles, diagnoses, 60.0, 70.0) is None


def test_table_positions_map_to_plant_samples():
    feed = [(0, 0.0), (10, 0.0), (20, 2.0), (30, 4.0), (40, 6.0)]     # at rest, then 0.2 mm per sample
    assert stretch_samples(feed, 1.0, 5.0) == (15, 35)
    with pytest.raises(Exception, match="outside"):
        stretch_samples(feed, 1.0, 7.0)


def test_once_per_revolution_amplitude_over_whole_revolutions():
    th = np.linspace(0.3, 3.5 * 2 * np.pi, 20001)
    y = 4.0 * np.cos(th - 0.7) + 1.5 * np.cos(2 * th) + 10.0
    amp, revs = once_per_rev_um(th, y)
    assert revs == 3 and amp == pytest.approx(4.0, rel=1e-3)
    assert math.isnan(once_per_rev_um(th[:100], y[:100])[0])


def test_the_true_vibration_is_taken_from_the_samples_of_the_stretch():
    n = 40000                                      # 10 kHz rows of 10 control periods each, 1 rev per 400 rows
    th = np.arange(n) * (2 * np.pi / 400)
    idx = np.arange(n) // 10
    rec = {"sample_index": idx, "revolution": (th // (2 * np.pi)).astype(int), "angle_rad": np.mod(th, 2 * np.pi),
           "cutterhead_um": np.where(idx < 2000, 5.0, 0.5) * np.cos(th)}
    early = true_vibration(rec, 100, 900, None, 1500.0)
    late = true_vibration(rec, 2500, 3500, None, 1500.0)
    assert early["true_vibration_um"] == pytest.approx(5.0, rel=1e-3)
    assert late["true_vibration_um"] == pytest.approx(0.5, rel=1e-3)
    assert early["true_vibration_samples"] == [100, 900] and early["true_vibration_revolutions"] >= 1


def test_the_classifier_gets_the_gauge_readings_apart_from_the_controllers_reference():
    """The demo's vibration step gives runout_reference zeros (imbalance only); defect_classifier still gets the
    dial gauge's readings, what read them and their error bound (setting error + half a graduation)."""
    from planer_bringup.cutting import TABLE_8_7_CUTTERHEAD, static_measurement
    from planer_bringup.dial_gauge import DialGauge
    head = TABLE_8_7_CUTTERHEAD
    static = static_measurement(head, 3)
    p = classifier_parameters(static, head.reference_knife)
    assert p["measured_runouts_um"] == list(static["measured_runout_um"])
    assert p["runout_error_um"] == DialGauge().max_error_um == 2.5
    assert p["measured_reference_knife"] == head.reference_knife
    assert "dial gauge" in p["measured_runouts_source"] and "seed 3" in p["measured_runouts_source"]
    specs = {s.executable: s for s in graph_nodes(3000.0, 200.0, [0.0] * 4, 3, controller="lqg",
                                                  classifier_params=p)}
    assert specs["runout_reference"].parameters["runouts_um"] == [0.0] * 4
    assert specs["defect_classifier"].parameters["measured_runouts_um"] == p["measured_runouts_um"]
    assert "-p" in specs["defect_classifier"].ros_args()
    assert "measured_runouts_um" not in graph_nodes(3000.0, 200.0, [0.0] * 4, 3)[-1].parameters
