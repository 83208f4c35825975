# The two commands: `make run` and `make test`. Both bootstrap whatever is missing.
SHELL := /bin/bash
IN_ENV := source scripts/env.sh &&
ARGS ?=

.PHONY: setup run test bench clean
setup:
	@bash scripts/setup.sh

run: setup
	@$(IN_ENV) python scripts/launch.py $(ARGS)

test: setup
	@bash scripts/test_deps.sh
	@$(IN_ENV) python -m pytest

bench: setup
	@$(IN_ENV) python scripts/bench.py $(ARGS)

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log ros2_ws/build.log
