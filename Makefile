# The two commands a new user needs: `make demo` (set up, run the main job) and `make test`.
SHELL := /bin/bash
.DEFAULT_GOAL := help
ENV := source tools/env.sh &&

.PHONY: help setup demo demo-real demo-renders demo-core test test-core lint bench bench-ros clean

help:
	@echo "make demo          set up (first time: a few minutes) and run the ROS demo on the vendored REAL"
	@echo "                   footage (4 cameras 1088x1920), default pipeline: every person with its id"
	@echo "make test          set up and run all tests"
	@echo "make demo-renders  the ROS demo on a rendered clip (held-out motion, ground truth), live_alg"
	@echo "make demo-real     the same as make demo (kept for scripts)"
	@echo "make lint          ruff lint and format check (CI runs it before the tests)"
	@echo "make demo-core     the core library's demo (no ROS): triangulation baselines, pipeline timing"
	@echo "make bench         speed benchmarks (prints Markdown tables)"
	@echo "make bench-ros     the node's 5-minute performance run: 4 cameras, 1000x1000, 25 Hz"

setup:
	@bash tools/setup.sh

# The real footage through the node's default pipeline (the CLI's own default is the rendered clip).
demo: setup
	@$(ENV) python -m learnable_triangulation.tools.demo --out out/demo --footage balancing

demo-real: demo

demo-renders: setup
	@$(ENV) python -m learnable_triangulation.tools.demo --out out/demo

demo-core: setup
	@$(ENV) python -m lt_core.tools.demo --out out/demo-core

test: setup
	@$(ENV) python -m pytest -n 2 -q tests

test-core: setup
	@$(ENV) python -m pytest -n 2 -q tests/core

lint: setup
	@$(ENV) ruff check . && ruff format --check .

bench: setup
	@$(ENV) python -m lt_core.benchmarks.run

bench-ros: setup
	@$(ENV) python -m learnable_triangulation.tools.bench_decode --out out/demo
	@$(ENV) python -m learnable_triangulation.tools.demo --out out/demo --duration 300

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log out
