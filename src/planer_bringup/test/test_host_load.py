"""CpuPressure: the share of a run during which a runnable task waited for a CPU (PSI)."""
import pytest

from planer_bringup.host_load import CpuPressure

pytestmark = pytest.mark.unit


def _psi(tmp_path, total_us):
    f = tmp_path / "cpu"
    f.write_text(f"some avg10=1.00 avg60=1.00 avg300=1.00 total={total_us}\n"
                 "full avg10=0.00 avg60=0.00 avg300=0.00 total=0\n")
    return f


def test_the_pressure_is_the_growth_of_some_total_over_the_wall_time(tmp_path, monkeypatch):
    f = _psi(tmp_path, 1_000_000)
    clock = iter([100.0, 102.0])
    monkeypatch.setattr("planer_bringup.host_load.time.monotonic", lambda: next(clock))
    with CpuPressure(str(f)) as p:
        _psi(tmp_path, 1_500_000)            # 0.5 s of waiting in 2 s
    r = p.result()
    assert r["cpu_pressure_some_pct"] == 25.0 and r["wall_s"] == 2.0 and r["cores"] >= 1


def test_no_psi_gives_none_not_an_error(tmp_path):
    with CpuPressure(str(tmp_path / "missing")) as p:
        pass
    assert p.result()["cpu_pressure_some_pct"] is None
