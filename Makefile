# The two set-up commands: `make demo` (main job) and `make test` (whole suite).
# Each creates .venv and installs the pinned requirements itself.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test venv bench-sim clean

$(STAMP): requirements.txt pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps -e .
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/ropedreamer demo --out demo_out

test: $(STAMP)
	$(PY) -m pytest -q

bench-sim: $(STAMP)
	$(VENV)/bin/ropedreamer bench-sim --actions 20

clean:
	rm -rf demo_out .pytest_cache
