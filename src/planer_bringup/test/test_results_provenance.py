"""Figures carry their provenance, and `make results` refuses a JSON older than the code it measures."""
import json
import os
import subprocess

import pytest

from planer_bringup import results
from planer_tools.provenance import provenance

pytestmark = pytest.mark.unit

DEMO = {"surface_defect": {"visible_knives": [3], "pitch_mm": 1.25, "marks": 7}}


def _git(repo, *args):
    env = dict(os.environ, GIT_AUTHOR_NAME="t", GIT_AUTHOR_EMAIL="t@example.com", GIT_COMMITTER_NAME="t",
               GIT_COMMITTER_EMAIL="t@example.com")
    out = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, env=env, check=True)
    return out.stdout.strip()


def _commit(repo, path, text):
    (repo / path).parent.mkdir(parents=True, exist_ok=True)
    (repo / path).write_text(text)
    _git(repo, "add", path)
    _git(repo, "commit", "-q", "-m", f"change {path}")
    return _git(repo, "rev-parse", "HEAD")


@pytest.fixture
def repo(tmp_path):
    r = tmp_path / "repo"
    r.mkdir()
    _git(r, "init", "-q")
    _commit(r, "src/pkg/pkg/code.py", "X = 1\n")
    return r


def _demo_json(path, commit, **extra):
    prov = {"commit": commit, "dirty": False, "date_utc": "2026-12-25T08:00:00Z", "host_cores": 2,
            "command": "make demo", **extra}
    path.write_text(json.dumps({**DEMO, "provenance": prov}))
    return path


def test_a_current_json_renders_with_its_commit_date_cores_and_command(repo, tmp_path):
    demo = _demo_json(tmp_path / "demo.json", _git(repo, "rev-parse", "HEAD"))
    _commit(repo, "README.md", "words\n")                          # not what the demo measures
    _commit(repo, "src/pkg/test/test_code.py", "def test(): pass\n")   # nor are the tests
    text, _ = results.render({"demo": demo}, repo=repo)
    commit = json.loads(demo.read_text())["provenance"]["commit"]
    assert f"From `{demo}` (commit {commit[:10]}, 2026-12-25T08:00:00Z, 2 cores, `make demo`)." in text
    assert results.STALE_MARK not in text


def test_a_json_older_than_the_code_is_refused_in_one_line_and_nothing_is_written(repo, tmp_path, capsys,
                                                                                   monkeypatch):
    old = _git(repo, "rev-parse", "HEAD")
    new = _commit(repo, "src/pkg/pkg/code.py", "X = 2\n")
    demo = _demo_json(tmp_path / "demo.json", old)
    with pytest.raises(results.ResultsError, match=f"is stale: its commit {old[:10]} is older than {new[:10]}"):
        results.render({"demo": demo}, repo=repo)
    monkeypatch.chdir(repo)
    out = tmp_path / "results.md"
    assert results.main(["--demo", str(demo), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "--stale-ok" in err and "make demo" in err, err
    assert not out.exists()
    # told --stale-ok, it renders and says the section is stale, and why
    assert results.main(["--demo", str(demo), "--out", str(out), "--stale-ok"]) == 0
    assert f"{results.STALE_MARK} its commit {old[:10]} is older than {new[:10]}" in out.read_text()


@pytest.mark.parametrize("prov, says", [(None, "records no commit"), ({"commit": None}, "records no commit"),
                                        ({"commit": "0" * 40}, "is not in this checkout")])
def test_a_json_without_a_known_commit_is_refused(repo, tmp_path, prov, says):
    demo = tmp_path / "demo.json"
    demo.write_text(json.dumps({**DEMO, **({"provenance": prov} if prov is not None else {})}))
    with pytest.raises(results.ResultsError, match=says):
        results.render({"demo": demo}, repo=repo)


def test_a_kept_section_from_older_code_is_marked_stale(repo, tmp_path):
    demo = _demo_json(tmp_path / "demo.json", _git(repo, "rev-parse", "HEAD"))
    previous, _ = results.render({"demo": demo}, repo=repo)
    assert results.STALE_MARK not in previous
    demo.unlink()
    kept, _ = results.render({"demo": demo}, previous=previous, repo=repo)
    assert results.STALE_MARK not in kept                        # still current
    _commit(repo, "src/pkg/pkg/code.py", "X = 3\n")
    text, _ = results.render({"demo": demo}, previous=previous, repo=repo)
    assert text.count(results.STALE_MARK) == 1 and "is older than" in text
    again, _ = results.render({"demo": demo}, previous=text, repo=repo)
    assert again.count(results.STALE_MARK) == 1                  # marked once


def test_provenance_records_the_checkout_it_runs_in(repo):
    p = provenance("make demo", cwd=str(repo))
    assert p["commit"] == _git(repo, "rev-parse", "HEAD") and p["dirty"] is False
    assert p["host_cores"] == os.cpu_count() and p["command"] == "make demo"
    assert p["date_utc"].endswith("Z") and p["date_utc"][:2] == "20"
    (repo / "src/pkg/pkg/code.py").write_text("X = 9\n")
    assert provenance(cwd=str(repo))["dirty"] is True


def test_every_figure_measured_by_hand_names_its_commit_date_and_cores():
    """docs/results.md's hand section is kept as it is by `make results`: each subsection carries its own
    provenance line (commit, date, cores) and at least one command in backticks."""
    import pathlib
    import re
    text = (pathlib.Path(__file__).resolve().parents[3] / "docs" / "results.md").read_text()
    hand = text[text.index(results.HAND_HEADING):]
    subsections = re.split(r"^### ", hand, flags=re.M)[1:]
    assert subsections, "no subsection under Measured by hand"
    line = re.compile(r"^Provenance: recorded with commit `[0-9a-f]{7,40}` \(\d{4}-\d{2}-\d{2}\), \d+-core host", re.M)
    for sub in subsections:
        title = sub.splitlines()[0]
        assert line.search(sub), f"'{title}' carries no provenance line"
        assert re.search(r"`[^`]*(planer-|python|make |pytest|bench/)[^`]*`", sub), f"'{title}' names no command"
