# hhbus: the two commands of the README, and a few more.
#   make run     setup (if needed) + the default scenario (./hhbus run)
#   make test    setup (if needed) + the whole pytest suite
#   make setup   venv + pinned requirements + colcon build (tools/setup.sh; skips what is up to date)
#   make bench   setup (if needed) + every bench/*.py (each prints its figures)
#   make clean   remove the colcon build/install/log (keeps .venv)
SHELL := /bin/bash
.SHELLFLAGS := -euo pipefail -c
.DEFAULT_GOAL := help
# three workers on the two cores (pytest-xdist): every test file is one unit, heaviest first
# (tests/conftest.py); a third worker runs while the ROS graph tests wait on their node processes
# (about half of their time). PYTEST_ARGS=-q runs the suite in one process
PYTEST_ARGS ?= -q -n 3 --dist loadfile

.PHONY: help setup test run bench clean

help:
	@sed -n '2,6p' Makefile | sed 's/^# \{0,1\}//'

setup:
	@tools/setup.sh

test: setup
	tools/env.sh python -m pytest tests $(PYTEST_ARGS)

run: setup
	./hhbus run

bench: setup
	@shopt -s nullglob; benches=(bench/*.py); \
	if [ $${#benches[@]} -eq 0 ]; then echo "make bench: no bench/*.py yet"; exit 0; fi; \
	for b in "$${benches[@]}"; do echo "== $$b"; tools/env.sh python "$$b"; done

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log
