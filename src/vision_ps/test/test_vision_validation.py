"""Frame validation for the pipeline node: every reason a frame is skipped."""
import numpy as np
import pytest

from vision_ps.validation import REASONS, FrameInfo, validate_frame

pytestmark = pytest.mark.unit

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


def _spots(fraction, size=4, shape=SHAPE, seed=0):
    """A uint8 frame with clipped size x size spots on a size-spaced grid covering ``fraction``."""
    img = _img(shape=shape)
    rng = np.random.default_rng(seed)
    cells = [(r, c) for r in range(0, shape[0] - size, 2 * size) for c in range(0, shape[1] - size, 2 * size)]
    for k in rng.choice(len(cells), int(round(fraction * img.size / size ** 2)), replace=False):
        r, c = cells[k]
        img[r:r + size, c:c + size] = 255
    return img


def test_scattered_highlights_are_tolerated_up_to_the_coverage_limit():
    img = _spots(0.05)                                   # 5 % clipped, dilated: ~20 % of the frame
    check = validate_frame(img, 1, 1171, _partner())
    assert check.valid and check.saturated_fraction == pytest.approx(0.05, abs=0.002)
    burnt = _spots(0.2)                                  # dilated: > 50 % of the frame
    check = validate_frame(burnt, 1, 1171, _partner())
    assert check.reason == "saturated" and "highlights cover" in check.detail and "at most 50 %" in check.detail
    assert validate_frame(burnt, 1, 1171, _partner(), max_highlight_fraction=0.9,
                          max_untrusted_column_fraction=1.0).valid      # the limits are parameters


@pytest.mark.parametrize("columns,valid", [(12, True), (40, False)])
def test_saturated_columns_refused_above_two_percent(columns, valid):
    """Fully clipped columns (a streak across the rows) widen by the 2-px dilation: 12 -> 16 columns
    (1.2 % of 1292) pass, 40 -> 44 (3.4 %) are refused."""
    img = _img()
    img[:, 600:600 + columns] = 255
    check = validate_frame(img, 1, 1171, _partner())
    assert check.valid is valid
    if not valid:
        assert check.reason == "saturated" and "of the columns keep fewer than 25 %" in check.detail
        assert "columns 598-641" in check.detail and "expected at most 2 %" in check.detail


def test_static_pair_and_unpaired_first_frame():
    assert validate_frame(_img(), 1, 1000, _partner(count=1000)).valid  # stationary sample
    assert validate_frame(_img(), 0, 0, None, require_partner=False).valid
    info = FrameInfo.of(_img(), 0, 12)
    assert info == FrameInfo(SHAPE, "uint8", 0, 12)
