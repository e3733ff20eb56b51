"""The fixed frames' transforms (REP 103): eq. 6.1's probe frame, the cut surface, the camera looking down."""
import math

import numpy as np
import pytest

from planer_tools import frames

pytestmark = pytest.mark.unit


def _matrix(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _tree(**kw):
    args = dict(knife_radius_mm=60.0, cutterhead_offset_mm=150.0, camera_distance_mm=185.0, front_bearing_mm=-40.0)
    args.update(kw)
    return {child: (parent, np.array(t), _matrix(q)) for parent, child, t, q in frames.static_transforms(**args)}


def _in_cutterhead(tree, frame, p=(0.0, 0.0, 0.0), direction=False):
    p = np.asarray(p, float)
    while frame != frames.CUTTERHEAD:
        parent, t, r = tree[frame]
        p = r @ p + (0.0 if direction else t)
        frame = parent
    return p


def test_every_fixed_frame_hangs_from_the_cutterhead_once_with_unit_quaternions():
    transforms = frames.static_transforms(60.0, 150.0, 185.0)
    children = [c for _, c, _, _ in transforms]
    assert sorted(children + [frames.CUTTERHEAD]) == sorted(frames.FIXED_FRAMES)
    assert all(abs(sum(v * v for v in q) - 1.0) < 1e-12 for _, _, _, q in transforms)


def test_the_probe_frame_is_eq_6_1():
    tree = _tree()
    _, _, r = tree[frames.SENSOR]
    for a, b in ((1.0, 0.0), (0.0, 1.0), (2.5, -1.5)):
        x_a, y_a, z_a = r @ np.array([a, b, 0.0])
        assert (x_a, y_a) == pytest.approx(frames.sensor_to_actuator_um(a, b)) and z_a == pytest.approx(0.0)


def test_actuator_axes_are_feed_and_up_and_the_camera_looks_down_at_the_surface_downstream():
    tree = _tree()
    assert _in_cutterhead(tree, frames.ACTUATOR, (1, 0, 0), True) == pytest.approx([1, 0, 0])   # x_a: the feed
    assert _in_cutterhead(tree, frames.ACTUATOR, (0, 1, 0), True) == pytest.approx([0, 0, 1])   # y_a: up
    assert _in_cutterhead(tree, frames.ACTUATOR) == pytest.approx([0, -0.040, 0])                # the bearing
    assert _in_cutterhead(tree, frames.WORKPIECE) == pytest.approx([0, 0, -0.060])               # the cut surface
    assert _in_cutterhead(tree, frames.CAMERA_OPTICAL) == pytest.approx([0.150, 0, 0.125])
    assert _in_cutterhead(tree, frames.CAMERA_OPTICAL, (0, 0, 1), True) == pytest.approx([0, 0, -1])  # z: down
    assert _in_cutterhead(tree, frames.CAMERA_OPTICAL, (1, 0, 0), True) == pytest.approx([1, 0, 0])   # x: feed


@pytest.mark.parametrize("bad, says", [(dict(knife_radius_mm=0.0), "knife_radius_mm = 0.0: expected a positive"),
                                       (dict(camera_distance_mm=math.nan), "camera_distance_mm = nan"),
                                       (dict(cutterhead_offset_mm=math.inf), "cutterhead_offset_mm = inf")])
def test_bad_geometry_is_refused_naming_the_parameter(bad, says):
    with pytest.raises(ValueError, match=says):
        _tree(**bad)
