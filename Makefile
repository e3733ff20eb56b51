# The project's commands. `make test` and `make demo` set up a bare machine by themselves.
SHELL := /bin/bash
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

VENV_STAMP := .venv/.planer-bootstrap
BUILD_STAMP := install/.planer-built
SOURCES := colcon.meta $(shell find src -type f -not -path '*/__pycache__/*' -not -name '*.pyc' -not -path '*/.pytest_cache/*' -not -path '*/.hypothesis/*' 2>/dev/null)
WITH_ENV := tools/with-env
# Test tiers by marker (pytest.ini; tools/run-tests runs them, PLANER_TEST_JOBS workers, PYTEST_ARGS extra).
RUN_TESTS := tools/run-tests

.PHONY: test test-fast test-scenario test-graph test-realtime lint demo bench soak results build bootstrap clean help

help:
	@echo "make test | test-fast | test-scenario | test-graph | test-realtime | lint | demo | bench | soak | results | build | clean"

bootstrap:
	@tools/bootstrap.sh

build: bootstrap
	@$(MAKE) --no-print-directory $(BUILD_STAMP)

# Rebuilt only when a source file or the venv changed.
$(BUILD_STAMP): $(VENV_STAMP) $(SOURCES)
	@mkdir -p log
	@echo "build: colcon build (output in log/colcon-build.log)" >&2
	@$(WITH_ENV) colcon --log-base log build --metas colcon.meta --event-handlers console_cohesion- summary+ \
	  --cmake-args -DPython3_EXECUTABLE="$(CURDIR)/.venv/bin/python" >log/colcon-build.log 2>&1 \
	  || { tail -n 40 log/colcon-build.log >&2; \
	       echo "build: colcon build failed; full output in log/colcon-build.log" >&2; exit 1; }
	@touch $@

# ruff, pinned in the lock files, configured in ruff.toml; `make test` and `make test-fast` run it first.
lint: bootstrap
	@.venv/bin/ruff check --quiet .

# Every tier: unit and scenario in parallel, then graph in parallel, then realtime alone; the 25 slowest at the end.
test: lint build
	@$(RUN_TESTS) all

# The edit-test loop: the unit tier only (no DDS, no closed-loop runs).
test-fast: lint build
	@$(RUN_TESTS) unit

test-scenario: lint build
	@$(RUN_TESTS) scenario

test-graph: lint build
	@$(RUN_TESTS) graph

test-realtime: lint build
	@$(RUN_TESTS) realtime

demo: build
	@$(WITH_ENV) planer-demo
	@$(MAKE) --no-print-directory results

bench: build
	@mkdir -p out
	@$(WITH_ENV) python bench/run_all.py --out out/bench.json

soak: build
	@mkdir -p out
	@$(WITH_ENV) python bench/soak.py --minutes 10 --out out/soak.json

# docs/results.md from whichever of out/demo.json, out/bench.json, out/soak.json exist (plain Python, no build).
results:
	@PYTHONPATH=src/planer_bringup python3 -m planer_bringup.results $(if $(STALE_OK),--stale-ok) \
	  --demo out/demo.json --bench out/bench.json --soak out/soak.json --out docs/results.md

clean:
	rm -rf build install log out

# Any other target: one line, exit 2.
.DEFAULT:
	$(error unknown target '$@' (known: test test-fast test-scenario test-graph test-realtime lint demo bench soak results build clean))
