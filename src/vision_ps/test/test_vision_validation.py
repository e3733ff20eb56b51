"""Frame validation for the pipeline node: every reason a frame is skipped."""
import numpy as np
import pytest

from vision_ps.validation import REASONS, FrameInfo, validate_frame

SHAPE = (964, 1292)


def _img(dtype=np.uint8, shape=SHAPE, value=100):
    return np.full(shape, value, dtype)


def _partner(light=0, count=1000, dtype="uint8", shape=SHAPE):
    return FrameInfo(shape, dtype, light, count)


def test_good_pair_is_valid():
    check = validate_frame(_img(), 1, 1171, _partner())
    assert check.valid and check.reason == "ok" and bool(check)
    assert validate_frame(_img(np.uint16, value=4000), 1, 1171,
                          _partner(dtype="uint16"), bits=12).valid


@pytest.mark.parametrize("image,light,count,partner,kw,reason", [
    (_img(shape=(480, 640)), 1, 1171, _partner(), {}, "wrong_size"),
    (np.zeros((964, 1292, 3), np.uint8), 1, 1171, _partner(), {}, "wrong_size"),
    (_img(np.float32), 1, 1171, _partner(), {}, "wrong_type"),
    (_img(), 7, 1171, _partner(), {}, "bad_light"),
    (_img(), 1, 1171, None, {}, "missing_partner"),
    (_img(), 0, 1171, _partner(light=0), {}, "same_light"),
    (_img(), 1, 900, _partner(count=1000), {}, "encoder_backwards"),
    (_img(), 1, 1000, _partner(count=1000), {"moving": True}, "encoder_stalled"),
    (_img(), 1, 1000 + 6000, _partner(), {}, "shift_too_large"),
    (_img(value=255), 1, 1171, _partner(), {}, "saturated"),
    (_img(np.uint16, value=4095), 1, 1171, _partner(dtype="uint16"), {"bits": 12}, "saturated"),
    (_img(), 1, 1171, _partner(dtype="uint16"), {}, "wrong_type"),
    (_img(), 1, 1171, _partner(shape=(100, 100)), {}, "wrong_size"),
])
def test_invalid_frames_are_named(image, light, count, partner, kw, reason):
    check = validate_frame(image, light, count, partner, **kw)
    assert not check.valid and check.reason == reason
    assert reason in REASONS
    assert "\n" not in check.detail and "expected" in check.detail


def test_saturation_threshold_is_a_fraction():
    img = _img()
    img.flat[: int(0.005 * img.size)] = 255  # 0.5 % clipped: tolerated at the 1 % default
    assert validate_frame(img, 1, 1171, _partner()).valid
    assert validate_frame(img, 1, 1171, _partner(), saturation_fraction=0.001).reason == "saturated"


def test_static_pair_and_unpaired_first_frame():
    assert validate_frame(_img(), 1, 1000, _partner(count=1000)).valid  # stationary sample
    assert validate_frame(_img(), 0, 0, None, require_partner=False).valid
    info = FrameInfo.of(_img(), 0, 12)
    assert info == FrameInfo(SHAPE, "uint8", 0, 12)
