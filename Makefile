# emotive_ros: one-command set-up, demo, tests.
# `make demo` and `make test` each run `make setup` first; set-up is idempotent
# (a stamp file in the venv is remade only when its inputs change).

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.emotive-setup
OUT ?= out/demo
PYTEST_ARGS ?=

# Everything that DDS starts stays on the loopback.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

SETUP_INPUTS := requirements.txt constraints.txt setup.py setup.cfg package.xml \
	$(shell find msg_adapters/msg_defs -type f -name "*.msg" 2>/dev/null) $(wildcard scripts/build_interfaces.py)

.PHONY: setup test demo lint bench clean

setup: $(STAMP)

$(STAMP): $(SETUP_INPUTS)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.txt -c constraints.txt
	@if [ -f scripts/build_interfaces.py ]; then $(PY) scripts/build_interfaces.py; fi
	$(PY) -m pip install -q --disable-pip-version-check --no-build-isolation --no-deps -e .
	@touch $@

test: setup
	$(PY) -m pytest test $(PYTEST_ARGS)

demo: setup
	$(PY) -m emotive_ros.demo --out $(OUT)

# ruff, then mypy (mypy.ini: the packages and rules; its incremental cache is .mypy_cache/)
lint: setup
	$(VENV)/bin/ruff check .
	$(PY) -m mypy --python-executable $(PY)

bench: setup
	@for b in bench/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info out
