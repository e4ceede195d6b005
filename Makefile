# flexarm: one-command setup. `make demo` and `make test` create/refresh .venv on demand.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python

# Every process started from here keeps DDS on loopback, in its own domain: the ROS_DOMAIN_ID
# set in the environment, else one drawn at random for this make run in 1..101 (the test
# suite uses it too, and its nodes live in a namespace of their own per run).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
ifeq ($(origin ROS_DOMAIN_ID),undefined)
ROS_DOMAIN_ID := $(shell echo $$(( (RANDOM * 32768 + RANDOM) % 101 + 1 )))
endif
export ROS_DOMAIN_ID
export VENV

.PHONY: venv test test-quick demo bench clean-venv

venv:
	@tools/setup_env.sh

# Two lanes: the tests that start no ROS node on two workers (pytest-xdist; CPU-bound, each
# worker its own process), then the ROS tests one at a time (their rates and timeouts are
# measured against the wall clock, which a second worker beside them would disturb). Both run
# whatever the first gives; the target fails if either does.
test: venv
	@$(PY) -m pytest -q -n 2 -m "not ros"; a=$$?; \
	$(PY) -m pytest -q -m ros; b=$$?; \
	if [ $$a -ne 0 ] || [ $$b -ne 0 ]; then exit 1; fi

# The quick lane: no ROS nodes or DDS, no test marked slow (pytest.ini). `make test` runs all.
test-quick: venv
	$(PY) -m pytest -q -m "not ros and not slow"

demo: venv
	$(VENV)/bin/flexarm demo

bench: venv
	@set -e; shopt -s nullglob; files=(benchmarks/*.py); \
	if [ $${#files[@]} -eq 0 ]; then echo "no benchmarks yet (benchmarks/*.py)"; fi; \
	for f in "$${files[@]}"; do echo "== $$f"; $(PY) "$$f"; done

# Forces a full rebuild of the environment on the next `make venv`.
clean-venv:
	rm -rf $(VENV)/.flexarm-stamps build/flexarm_interfaces
