# airbrake_ros: `make demo` and `make test` create the environment when missing
# (tools/setup_env.sh: .venv/ with CPython 3.11, pinned wheels, airbrake_msgs built
# with rosidl, airbrake_ros editable) and skip that work when nothing changed.
SHELL := /bin/bash
.SHELLFLAGS := -euo pipefail -c

VENV := .venv
PY := $(VENV)/bin/python

# DDS on loopback only, for every target.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.DEFAULT_GOAL := test

# `make test` in two runs: the ROS-free tests (the core's mathematics, the twin, the
# scoreboards, the architecture checks: no DDS, no timing) on both cores with
# pytest-xdist, a file per worker; then everything else one test at a time, alone on the
# machine, as the DDS and realtime tests need.
ROS_FREE_TESTS := test/core test/analysis test/test_architecture.py test/test_cli.py \
	test/test_comparison.py test/test_fault_goals.py test/test_fault_losses.py \
	test/test_lifecycle_order.py test/test_lpv_file.py test/test_lpv_tables.py \
	test/test_realtime_env.py test/test_robustness_campaign.py test/test_stamped_inbox.py \
	test/test_suite.py
.PHONY: env demo test lint clean distclean

env:
	tools/setup_env.sh

demo: env
demo: export RMW_IMPLEMENTATION := rmw_fastrtps_cpp
demo: export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)$(if $(AMENT_PREFIX_PATH),:$(AMENT_PREFIX_PATH))
demo:
	$(VENV)/bin/airbrake compare --scenario paper_steps --controllers pid gs_mpc --out out/demo --overwrite
	$(VENV)/bin/airbrake compare --scenario complex_profile --controllers pid gs_mpc --out out/demo_complex --overwrite
	$(VENV)/bin/airbrake robustness --out out/demo

test: env
test: export RMW_IMPLEMENTATION := rmw_fastrtps_cpp
test: export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)$(if $(AMENT_PREFIX_PATH),:$(AMENT_PREFIX_PATH))
test:
	rc=0; \
	$(PY) -m pytest -q -rs -n 2 --dist loadfile $(ROS_FREE_TESTS) || rc=$$?; \
	$(PY) -m pytest -q -rs test $(addprefix --ignore=,$(ROS_FREE_TESTS)) || rc=$$?; \
	exit $$rc

# The architecture checks alone (also part of `make test`): import contracts and lint.
lint: env
	$(VENV)/bin/lint-imports
	$(VENV)/bin/ruff check airbrake_ros

# Build products and outputs; the venv stays (its stamps keep the no-op fast).
clean:
	rm -rf build install log out .pytest_cache
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

# Everything, the venv included: the next `make` starts from scratch.
distclean: clean
	rm -rf $(VENV)
