"""Two drivers on one domain: the stream taken first is kept, the other's samples refused."""
import pytest

from planer_tools.first_source import FirstSource

pytestmark = pytest.mark.unit


def test_a_second_driver_started_later_is_refused_and_counted():
    src = FirstSource("/spindle/sample")
    taken = []
    for i in range(200):
        a = 5000 + i                                   # the driver taken first, 5 s in
        taken.append(src.take(a, a + 1, 0.001 * i, publisher_count=2))
        taken.append(src.take(i, i + 1, 0.001 * i, publisher_count=2))     # the second, from 0
    assert taken[0::2] == [True] * 200 and taken[1::2] == [False] * 200
    assert src.refused == 200 and src.index == 5199 and src.handovers == 0
    src.publishers = ("/spindle_plant [gid 01]", "/spindle_plant [gid 02]")
    assert "2 publishers on /spindle/sample" in src.problem and "gid 02" in src.problem


def test_a_second_driver_ahead_is_refused_by_its_sequence_numbers():
    src = FirstSource("/spindle/sample")
    assert src.take(100, 101, 0.0, 1)
    # the other is 50 samples ahead but its sequence numbers jumped by 5000: not this publisher
    assert not src.take(150, 5101, 0.0, 2)
    assert src.take(101, 102, 0.001, 2)


def test_feed_samples_every_10_periods_and_skipped_samples_continue_the_stream():
    src = FirstSource("/feed/sample")
    assert all(src.take(10 * i, i + 1, 0.01 * i, 2) for i in range(50))
    assert src.take(1400, 52, 0.6, 2)                  # the driver skipped publishing 900 periods: index jumps more
    assert not src.take(1401, 40, 0.6, 2)              # sequence back: another publisher


def test_a_restarted_driver_is_taken_once_the_first_has_gone():
    src = FirstSource("/spindle/sample", release_after_s=1.0)
    assert src.take(9000, 9001, 10.0, 1)
    assert not src.take(0, 1, 10.01, 1)                # alone, but 10 ms ago: the graph may lag a new publisher
    assert src.take(0, 1, 10.1, 1)                     # alone on the graph and silent: a restart, taken
    assert src.handovers == 1 and src.index == 0
    assert not src.take(5000, 20, 10.2, 2)
    assert src.take(5001, 21, 11.5, 2)                  # the stream taken went silent for over 1 s
    assert src.handovers == 2


def test_without_sequence_numbers_the_index_alone_decides():
    src = FirstSource("/spindle/sample")
    assert src.take(10, None, 0.0, 2) and src.take(11, (1 << 64) - 1, 0.0, 2)
    assert not src.take(3, None, 0.0, 2) and not src.take(11 + 1001, None, 0.0, 2)


@pytest.mark.parametrize("kw", [{"max_index_gap": 0}, {"release_after_s": -1.0}])
def test_bad_settings_are_refused(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        FirstSource("/t", **kw)
