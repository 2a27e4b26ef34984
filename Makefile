# Entry points of the project. Every target that runs code first sets the
# environment up (scripts/setup.sh, fast when already done) and runs inside
# scripts/env.sh, so each works from a fresh clone.

SHELL := /bin/bash
.DEFAULT_GOAL := help
IN_ENV := bash -c 'set -euo pipefail; source scripts/env.sh && "$$@"' --

# Arguments passed on to pytest, e.g. make test PYTEST_ARGS='-k mzi -x'.
PYTEST_ARGS ?=

.PHONY: help setup build test test-core demo lint bench clean distclean

help:
	@echo 'make demo       set everything up and run the demo'
	@echo 'make test       set everything up and run all tests'
	@echo 'make test-core  run the core library tests only (no ROS)'
	@echo 'make lint       flake8, pydocstyle and mypy (also part of make test)'
	@echo 'make bench      run the benchmarks, write benchmarks/REPORT.md (about 15 min)'
	@echo 'make setup      create .venv and build ros2_ws (idempotent)'
	@echo 'make build      force colcon build of ros2_ws'
	@echo 'make clean      remove ros2_ws build/install/log'
	@echo 'make distclean  clean and remove .venv'

setup:
	@bash scripts/setup.sh

build:
	@FORCE_BUILD=1 bash scripts/setup.sh

test: setup
	@$(IN_ENV) python -m pytest ros2_ws/src/*/test tests $(PYTEST_ARGS)

test-core: setup
	@$(IN_ENV) python -m pytest ros2_ws/src/photonic_mesh/test -m 'not ros' $(PYTEST_ARGS)

# The demo: the core on its own, then the paper's MVM experiment through the
# ROS graph (chip node, lifecycle controllers and the orchestrator in
# lockstep): program the gate, calibrate the receiver, run the nine input
# vectors, print the table beside the paper's bits, record the bag, shut down;
# then draw the paper's figures (Fig. 6a-b from the bag, 8a-c from the report).
demo: setup
	@$(IN_ENV) python -m photonic_mesh.demo
	@$(IN_ENV) photonic mvm \
		ros2_ws/src/photonic_cli/config/paper_mvm.yaml --report reports/paper_mvm.json
	@bag=$$(ls -dt bags/*_paper2x2_paper_mvm | head -1) && \
		$(IN_ENV) photonic plot reports/paper_mvm.json --out reports/figures >/dev/null && \
		$(IN_ENV) photonic plot "$$bag" --out reports/figures >/dev/null && \
		echo "demo: report reports/paper_mvm.json, bag $$bag, figures reports/figures/"

lint: setup
	@$(IN_ENV) python -m pytest tests/test_lint.py $(PYTEST_ARGS)

bench: setup
	@$(IN_ENV) python benchmarks/run_all.py

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log

distclean: clean
	rm -rf .venv
