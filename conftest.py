"""The test tiers: every collected test has a tier, its closest tier marker (pytest.ini lists them).

A test module sets ``pytestmark = pytest.mark.<tier>``; a test that belongs to another tier than its module
carries its own marker, which wins. A test with no tier fails the collection naming it, so a tier can never
silently lose a test. `--tier unit,scenario` selects by that rule (`-m` would also match the module's).

DDS isolation: each test process gets a ROS domain of its own, so that pytest-xdist workers, and two suites
on one machine, never see each other's nodes: PLANER_TEST_DOMAIN_ID (default: from the pid of the run)
plus the xdist worker's index.
"""
import os

import pytest

TIERS = ("unit", "scenario", "graph", "realtime")
MAX_WORKERS = 4


def _test_domain_id() -> int:
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")        # "gw0", "gw1", ... in an xdist worker
    index = int(worker[2:]) if worker.startswith("gw") and worker[2:].isdigit() else 0
    run_pid = os.getppid() if worker else os.getpid()           # xdist workers are children of the run
    base = int(os.environ.get("PLANER_TEST_DOMAIN_ID", 10 + (run_pid % 20) * MAX_WORKERS))
    return base + index % MAX_WORKERS


os.environ["ROS_DOMAIN_ID"] = str(_test_domain_id())
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def tier_of(item) -> str | None:
    """The test's tier: its closest tier marker (a test's own marker overrides its module's)."""
    return next((m.name for m in item.iter_markers() if m.name in TIERS), None)


def pytest_collection_modifyitems(config, items):
    errors = [f"{item.nodeid}: no tier marker; expected one of {', '.join(TIERS)}"
              for item in items if tier_of(item) is None]
    if errors:
        raise pytest.UsageError("\n".join(errors))
    wanted = config.getoption("--tier")
    if wanted:
        tiers = [t.strip() for t in wanted.split(",")]
        unknown = [t for t in tiers if t not in TIERS]
        if unknown:
            raise pytest.UsageError(f"--tier {wanted}: unknown tier {unknown[0]!r}; expected {', '.join(TIERS)}")
        keep, drop = [], []
        for item in items:
            (keep if tier_of(item) in tiers else drop).append(item)
        config.hook.pytest_deselected(items=drop)
        items[:] = keep


def pytest_addoption(parser):
    parser.addoption("--tier", metavar="TIERS", default=None,
                     help="run only these tiers (comma-separated: unit, scenario, graph, realtime); a test's own "
                          "tier marker overrides its module's, which -m does not know")
    parser.addoption("--durations-json", metavar="PATH", default=None,
                     help="write each test's tier and duration (setup + call + teardown, s) to PATH as JSON")


def pytest_configure(config):
    path = config.getoption("--durations-json")
    if path and not hasattr(config, "workerinput"):        # the xdist controller (or a plain run) writes it
        config.pluginmanager.register(_DurationLog(path), "planer-durations-json")


class _DurationLog:
    """Each test's duration and tier as the run's reports give them (also from xdist workers)."""

    def __init__(self, path):
        self.path = path
        self.tests = {}

    def pytest_runtest_logreport(self, report):
        entry = self.tests.setdefault(report.nodeid, {"duration_s": 0.0, "outcome": "passed", "tier": None})
        entry["duration_s"] += report.duration
        entry["tier"] = entry["tier"] or getattr(report, "planer_tier", None)
        if report.failed:
            entry["outcome"] = "failed"
        elif report.skipped and report.when != "teardown":
            entry["outcome"] = "skipped"

    def pytest_sessionfinish(self, session):
        import json
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        with open(self.path, "w") as f:
            json.dump({"tests": self.tests}, f, indent=1, sort_keys=True)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    outcome.get_result().planer_tier = tier_of(item)    # travels with the report to the xdist controller
