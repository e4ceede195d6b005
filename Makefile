# flexarm: one-command setup. `make demo` and `make test` create/refresh .venv on demand.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python

# Every process started from here keeps DDS on loopback, in its own domain.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
ifeq ($(origin ROS_DOMAIN_ID),undefined)
ROS_DOMAIN_ID := $(shell echo $$(( $$$$ % 101 + 1 )))
endif
export ROS_DOMAIN_ID
export VENV

.PHONY: venv test test-quick demo bench clean-venv

venv:
	@tools/setup_env.sh

test: venv
	$(PY) -m pytest -q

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
