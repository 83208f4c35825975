# The two commands: `make run` and `make test`. Both bootstrap whatever is missing.
SHELL := /bin/bash
IN_ENV := source scripts/env.sh &&
ARGS ?=
# test files spread over this many pytest workers (0: one process); a file's tests stay on one worker
TEST_WORKERS ?= 2

.PHONY: setup run test bench clean
setup:
	@bash scripts/setup.sh

run: setup
	@$(IN_ENV) python scripts/launch.py $(ARGS)

test: setup
	@bash scripts/test_deps.sh
	@$(IN_ENV) python -m pytest -n $(TEST_WORKERS) --dist loadfile

bench: setup
	@$(IN_ENV) python scripts/bench.py $(ARGS)

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log ros2_ws/build.log
