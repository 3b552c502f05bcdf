# Fresh machine: `make run` and `make test` create .venv, install torch (CPU build) first, then the
# project with all extras. Re-installs only when pyproject.toml changes.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.lanenav-installed
OUT ?= runs

.PHONY: run test test-all bench install clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[all,test]'
	touch $(STAMP)

install: $(STAMP)

# the thesis's experiments on the built-in course: preset path (all four controllers, ~20 s) and vision
# mode (camera + lane net + pipeline; the proposed and the comparative controller, ~3 min on 2 cores)
run: $(STAMP)
	$(VENV)/bin/lanenav reproduce --mode preset --overwrite --out $(OUT)/preset
	$(VENV)/bin/lanenav reproduce --mode vision --controllers thesis huang2009 --overwrite --out $(OUT)/vision

test: $(STAMP)
	$(PY) -m pytest -q

test-all: $(STAMP)
	$(PY) -m pytest -q -m ""

bench: $(STAMP)
	$(VENV)/bin/lanenav bench

clean:
	rm -rf $(VENV) build *.egg-info
