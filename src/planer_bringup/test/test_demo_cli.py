"""planer-demo takes no arguments: --help describes it without running it, anything else is one line, exit 2."""
import pytest

from planer_bringup import demo

pytestmark = pytest.mark.unit


def test_help_describes_without_running(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as done:
        demo.main(["--help"])
    assert done.value.code == 0
    assert "the whole machine, end to end" in capsys.readouterr().out
    assert not (tmp_path / "out").exists()


def test_an_unknown_argument_is_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as done:
        demo.main(["--rpm", "3000"])
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("planer-demo: unrecognized arguments: --rpm 3000")
