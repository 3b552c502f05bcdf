# Fresh machine: `make run` and `make test` create .venv, install torch (CPU build) first, then the
# project with all extras. Re-installs only when pyproject.toml changes.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.lanenav-installed
OUT ?= runs

.PHONY: run reproduce test test-all bench install clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[all,test]'
	touch $(STAMP)

install: $(STAMP)

# a quick, complete first look on the default `field` robot: the thesis's preset experiment (all four
# controllers, tables 5.2/5.3 analogues, ~15 s), one vision lap of the proposed controller (camera + lane
# net + pipeline; ~1450 control periods of 0.1 s, a frame every 0.33 s) with its figures and an H.264 MP4
# of its first 20 s, and a summary of where everything is.
run: $(STAMP)
	$(VENV)/bin/lanenav reproduce --mode preset --overwrite --out $(OUT)/preset
	$(VENV)/bin/lanenav evaluate --mode vision --controller thesis --speed 2.0 \
		--video $(OUT)/vision-lap/lap.mp4 --video-seconds 20 --overwrite --out $(OUT)/vision-lap --json $(OUT)/vision-lap/lap.json
	@echo
	@echo "== outputs =="
	@echo "preset reproduction (tables 5.2/5.3): $(OUT)/preset/table.md, results.csv, trajectory_v*.png, timeseries_v*.png, mae_lateral.png"
	@echo "vision lap of thesis at 2.0 m/s:      $(OUT)/vision-lap/trajectory.png, timeseries.png, trace.csv, metrics.json"
	@echo "video (H.264, first 20 s, 10 fps = the control rate): $(OUT)/vision-lap/lap.mp4"
	@echo "full reproduction (tables 5.2-5.5, about 1 min on 2 cores): make reproduce"

# the full reproduction: preset and vision mode, all four controllers at both speeds
reproduce: $(STAMP)
	$(VENV)/bin/lanenav reproduce --mode preset --overwrite --out $(OUT)/preset
	$(VENV)/bin/lanenav reproduce --mode vision --overwrite --out $(OUT)/vision

test: $(STAMP)
	$(PY) -m pytest -q

test-all: $(STAMP)
	$(PY) -m pytest -q -m ""

bench: $(STAMP)
	$(VENV)/bin/lanenav bench

clean:
	rm -rf $(VENV) build *.egg-info
