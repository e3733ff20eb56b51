"""The one cuttermark table: building, unknown columns, rows, sub-tables, equality and the fill-in steps."""
import math

import numpy as np
import pytest

from planer_tools.cuttermark_table import CutterMarks

pytestmark = pytest.mark.unit


def _table(n=3):
    x = np.arange(n, dtype=float)
    return CutterMarks.build(x, np.ones(n), np.full(n, 2.0), x - 0.5, x + 0.5, np.full(n, 3.0), np.full(n, 3.0),
                             np.zeros(n), knife=np.arange(n) % 2, knife_count=2, pitch_mm=1.0)


def test_omitted_columns_are_unknown():
    t = _table()
    assert t.revolution.tolist() == [-1, -1, -1] and t.slot.tolist() == [-1, -1, -1]
    assert np.isnan(t.vertex_mm).all() and np.isnan(t.knife_error_rad).all()
    assert t.knife.dtype.kind == "i" and t.x_mm.dtype == np.float64


def test_a_column_of_the_wrong_length_is_refused():
    with pytest.raises(ValueError, match="column knife: got 2 values; expected 3"):
        CutterMarks.build(*([np.zeros(3)] * 8), knife=[0, 1])
    with pytest.raises(ValueError, match="no column 'rev'"):
        _table().with_columns(rev=[0, 0, 0])


def test_rows_are_numbers_and_masks_give_sub_tables():
    t = _table()
    rows = list(t)
    assert len(rows) == 3 and rows[1].x_mm == 1.0 and rows[1].knife == 1 and math.isnan(rows[1].vertex_mm)
    odd = t[t.knife == 1]
    assert len(odd) == 1 and odd.x_mm.tolist() == [1.0] and odd.knife_count == 2
    assert t[1:] == CutterMarks.build(t.x_mm[1:], t.width_mm[1:], t.height_um[1:], t.left_mm[1:], t.right_mm[1:],
                                      t.left_um[1:], t.right_um[1:], t.bottom_um[1:], knife=t.knife[1:],
                                      knife_count=2, pitch_mm=1.0)
    assert t != t.with_columns(bottom_um=[0.0, 0.0, 1.0]) and not CutterMarks.empty()


def test_attribution_and_rescaling_fill_columns():
    t = _table().with_knives([1, 0, 1], [0, 0, 1], [0.1, 0.0, -0.1])
    assert t.knife.tolist() == [1, 0, 1] and t.revolution.tolist() == [0, 0, 1]
    s = t.rescaled_heights(2.0, origin=0.0, new_origin=-1.0, normalised=True)
    assert s.height_um.tolist() == [4.0] * 3 and s.bottom_um.tolist() == [-1.0] * 3 and s.heights_normalised
    assert s.width_mm.tolist() == t.width_mm.tolist()
