# The two commands a new user needs: `make demo` (set up, run the main job) and `make test`.
SHELL := /bin/bash
.DEFAULT_GOAL := help
ENV := source tools/env.sh &&

.PHONY: help setup demo test test-core bench clean

help:
	@echo "make demo   set up (first time: a few minutes) and run the demo on built-in data"
	@echo "make test   set up and run all tests"
	@echo "make bench  speed benchmarks (prints a Markdown table)"

setup:
	@bash tools/setup.sh

demo: setup
	@$(ENV) python -m lt_core.tools.demo --out out/demo

test: setup
	@$(ENV) python -m pytest -n 2 -q tests

test-core: setup
	@$(ENV) python -m pytest -n 2 -q tests/core

bench: setup
	@$(ENV) python -m lt_core.benchmarks.run

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log out
