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
	$(VENV)/bin/ruff check kernels pipeline robot maps tests bench

# mutation score of the protocol, map formats, control law, histogram and horizon
# ([tool.mutmut] in pyproject.toml; docs/RELIABILITY.md); its kernel cache stays in mutants/
mutation: $(STAMP)
	WARP_CACHE_PATH=$(CURDIR)/mutants/warp-cache nice -n 15 $(VENV)/bin/mutmut run --max-children 2
	$(VENV)/bin/mutmut results

clean:
	rm -rf $(VENV) demo-output .pytest_cache .benchmarks
