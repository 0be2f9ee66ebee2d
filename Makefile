# gripperd: the two set-up commands of the README are `make run` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
CONFIG ?= config/sim.yaml

.PHONY: run test test-fast lint typecheck pytest hil bench venv venv-run clean

# The hot path's sources (pyproject.toml's [tool.gripperd] compiled): the install compiles
# them with mypyc (setup.py, docs/hot-path.md); after an edit of one, `make run` and
# `make test` recompile (.compiled below), so that neither runs a stale build.
HOT_SOURCES := $(shell $(PYTHON) -c 'import tomllib; \
	x = tomllib.load(open("pyproject.toml", "rb"))["tool"]["gripperd"]["compiled"]; \
	print(" ".join(m.replace(".", "/") + ".py" for m in x))')

# Three stamps: .installed-run for what `gripperd run` needs (the package, compiled, and
# its dependencies), .installed for the development set-up on top of it (the test and plot
# extras: pytest, mypy, ruff, scipy, matplotlib, ...), and .compiled for a hot path
# built from the sources as they are.  `make run` installs no extras.
$(VENV)/.installed-run: pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e .
	touch $@

# The extras' requirements only, one per line: installing '.[test,plot]' would compile
# the package again.
EXTRAS = $(PY) -c 'import tomllib; x = tomllib.load(open("pyproject.toml", "rb")); \
	print("\n".join(x["project"]["optional-dependencies"]["test"] + \
	x["project"]["optional-dependencies"]["plot"]))'

$(VENV)/.installed: $(VENV)/.installed-run
	$(EXTRAS) | $(PY) -m pip install --quiet -r /dev/stdin
	touch $@

# Recompiles only where a build can help (a source changed since, or the last build
# failed; hal.hot_path's rebuild_helps), then says what runs.
REBUILD_HELPS = $(PY) -c 'import sys, hal.hot_path as h; sys.exit(not h.HOT_PATH.rebuild_helps)'

$(VENV)/.compiled: $(VENV)/.installed-run $(HOT_SOURCES)
	if $(REBUILD_HELPS) 2>/dev/null; then $(PY) -m pip install --quiet --no-deps -e .; fi
	$(VENV)/bin/gripperd --version
	touch $@

venv-run: $(VENV)/.installed-run $(VENV)/.compiled
venv: $(VENV)/.installed $(VENV)/.compiled

## make run: gripperd on the simulated gripper, in the foreground (Ctrl-C stops it, coils off)
run: venv-run
	exec $(VENV)/bin/gripperd run --config $(CONFIG)

## make test: ruff, mypy --strict and the whole pytest suite (installs the test extras)
test: venv lint typecheck pytest

## make test-fast: the unit and property tests only (no process, nothing slow), for each
## edit: on the interpreted hot path (GRIPPERD_PURE=1), so that no edit waits for a build
test-fast: $(VENV)/.installed
	GRIPPERD_PURE=1 $(PY) -m pytest -q -m "not process and not slow and not hil" --ignore=tests/hil

## make lint: ruff, and the import layers of docs/architecture.md (pyproject.toml's contracts)
lint: $(VENV)/.installed
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/lint-imports

typecheck: $(VENV)/.installed
	$(VENV)/bin/mypy

# The optional SocketCAN VM runner of the development and CI machines, outside this repository.
VCAN_VM ?= ../shared/vcan/run-in-vcan-vm

pytest: venv
	$(PY) -m pytest -q --ignore=tests/hil
	$(MAKE) --no-print-directory hil

## make hil: the vcan hardware-in-the-loop suite: on this host's vcan0 if it has one,
## else inside the SocketCAN VM that VCAN_VM runs (where the kernel has no CAN), else skipped.
hil: venv
	@if [ -e /sys/class/net/vcan0 ]; then \
		echo "hil: on this host's vcan0"; $(PY) -m pytest -q tests/hil tests/test_can_backend.py; \
	elif [ -f $(VCAN_VM) ]; then \
		echo "hil: no vcan0 here; running tests/hil inside $(VCAN_VM)"; \
		PYTHONUNBUFFERED=1 bash $(VCAN_VM) $(PY) -m pytest -q -p no:cacheprovider tests/hil tests/test_can_backend.py; \
	else \
		echo "hil: no vcan0 and no $(VCAN_VM): the vcan tests skip (see README: modprobe vcan)"; \
		$(PY) -m pytest -q tests/hil; \
	fi

## make bench: every benchmark of bench/ in one report, out/bench/report.md with plots
## (timing figures live here, not in tests; under 10 minutes on the 2-core development VM)
bench: venv
	$(PY) -m bench.report --out out/bench

## make bench-quick: a smoke run of every section of the report (well under a minute)
.PHONY: bench-quick
bench-quick: venv
	$(PY) -m bench.report --quick --out out/bench-quick

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache out build hal/_hot_path.json
	find hal gripperd -name '*.so' -delete
