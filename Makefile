# Two commands on a fresh machine: `make demo` and `make test`.
# Both bootstrap a local virtual environment in .venv (Python >= 3.11).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.exanav-installed
export WARP_CACHE_PATH ?= $(CURDIR)/$(VENV)/warp-cache

.PHONY: venv test demo bench lint mutation clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

demo: $(STAMP)
	$(VENV)/bin/exanav demo --out demo-output

bench: $(STAMP)
	$(PY) -m pytest bench -q --benchmark-columns=min,median,mean,max,rounds

lint: $(STAMP)
	$(VENV)/bin/ruff check exanav kernels pipeline robot maps tests bench

# mutation score of the protocol, map formats, control law, histogram and horizon
# ([tool.mutmut] in pyproject.toml; docs/RELIABILITY.md). mutmut names each mutant after its
# file's path and matches that name with the module the tests import (exanav.kernels.horizon),
# so it runs in a copy laid out as installed, build/mutation/exanav/kernels/..., which also
# keeps its results and kernel cache
MUTATION := build/mutation
mutation: $(STAMP)
	rm -rf $(MUTATION)/exanav $(MUTATION)/tests
	mkdir -p $(MUTATION)/exanav
	cp -a kernels pipeline robot maps exanav/__init__.py $(MUTATION)/exanav/
	cp -a tests pyproject.toml $(MUTATION)/
	cd $(MUTATION) && WARP_CACHE_PATH=$(CURDIR)/$(MUTATION)/warp-cache nice -n 15 \
		$(CURDIR)/$(VENV)/bin/mutmut run --max-children 2
	cd $(MUTATION) && $(CURDIR)/$(VENV)/bin/mutmut results

clean:
	rm -rf $(VENV) demo-output .pytest_cache .benchmarks
