"""The replay log reader refuses what it cannot play faithfully, naming the file, line and expectation."""
import pytest

from plant_sim.replay import ReplayLogError, read_log

pytestmark = pytest.mark.unit

HEADER = "time_s,encoder_count,index_seen,eddy_a_um,eddy_b_um,spindle_speed_rpm\n"
GOOD = "0.000,5,0,0.1,0.2,3000\n0.001,105,1,0.1,0.2,3000\n"


def _read(tmp_path, body):
    path = tmp_path / "log.csv"
    path.write_text(HEADER + body)
    return read_log(path)


def test_a_good_log_reads(tmp_path):
    log = _read(tmp_path, GOOD)
    assert [s.index_seen for s in log] == [False, True] and log[1].revolution == 0


@pytest.mark.parametrize("row, why", [
    ("0.002,205,yes,0.1,0.2,3000", "index_seen 'yes'; expected 0 or 1"),
    ("0.002,205,2,0.1,0.2,3000", "index_seen '2'; expected 0 or 1"),
    ("0.002,205,0,0.1,0.2,3000", "index_seen went from 1 to 0"),
    ("0.002,205,1,0.1,0.2,-3000", "spindle_speed_rpm -3000; expected 0..6000"),
    ("0.002,205,1,0.1,0.2,1e9", "spindle_speed_rpm 1e+09"),
    ("0.002,205,1,1e12,0.2,3000", "eddy-current reading 1e+12 um"),
    ("0.002,2000,1,0.1,0.2,3000", "encoder_count 2000; expected 0..1999"),
    ("0.0005,205,1,0.1,0.2,3000", "not after"),
])
def test_rows_it_cannot_play_are_refused_with_their_line(tmp_path, row, why):
    with pytest.raises(ReplayLogError) as err:
        _read(tmp_path, GOOD + row + "\n")
    assert ":4: " in str(err.value) and why in str(err.value)
