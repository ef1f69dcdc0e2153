# The two set-up commands: `make demo` (main job) and `make test` (whole suite).
# Each creates .venv and installs the pinned requirements itself.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

ROS_INSTALL := ros2_ws/install/ropedreamer_ros
ROS_STAMP := $(ROS_INSTALL)/share/ropedreamer_ros/package.xml
ROS_ENV := ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST PYTHONPATH=$(CURDIR)/$(ROS_INSTALL)/lib/python3.11/site-packages

.PHONY: demo demo-plan demo-offline test test-fast venv ros bench-sim bench-ros perception-eval benchmark plant-bugs clean

$(STAMP): requirements.txt pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet pip==24.3.1
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps -e .
	touch $(STAMP)

venv: $(STAMP)

$(ROS_STAMP): $(STAMP) $(wildcard ropedreamer_ros/*.* ropedreamer_ros/*/*)
	cd ros2_ws && ../$(VENV)/bin/colcon build

ros: $(ROS_STAMP)

# the main job: sim + predictor (shipped checkpoint) + recorder over ROS 2, a 50-action plan, the bag scored
demo: $(ROS_STAMP)
	rm -rf demo_out
	$(ROS_ENV) $(ROS_INSTALL)/lib/ropedreamer_ros/demo --out demo_out

# the planner closing the loop: sim + planner (shipped checkpoint) + recorder, a goal 10 actions away
demo-plan: $(ROS_STAMP)
	rm -rf demo_plan_out
	$(ROS_ENV) $(ROS_INSTALL)/lib/ropedreamer_ros/demo_plan --out demo_plan_out

# offline: simulate a few trajectories, train a tiny model, evaluate it
demo-offline: $(STAMP)
	$(VENV)/bin/ropedreamer demo --out demo_offline

LINTED := ropedreamer_core ropedreamer_ros tests tools examples

test: $(STAMP)
	$(VENV)/bin/ruff check $(LINTED)
	$(VENV)/bin/ruff format --check $(LINTED)
	$(PY) -m pytest -q

# the unit tests only (no ROS processes, no slow simulation or training tests): under a minute
test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not ros and not slow"

bench-sim: $(STAMP)
	$(VENV)/bin/ropedreamer bench-sim --actions 20

bench-ros: $(ROS_STAMP)
	$(ROS_ENV) $(ROS_INSTALL)/lib/ropedreamer_ros/bench

# the installed predictor fed as a robot feeds it (36-point noisy tracker frames, bare actions), scored:
# make perception-eval DATA=<dataset directory> (docs/ros.md, "A robot's client, measured over ROS")
perception-eval: $(ROS_STAMP)
	$(if $(DATA),,$(error give the dataset to replay: make perception-eval DATA=data/ds2000_test))
	$(ROS_ENV) $(ROS_INSTALL)/lib/ropedreamer_ros/perception_eval --data $(DATA) --out perception_eval_out

# RopeDreamer S, its deterministic ablation, GA-Net S and IN-BiLSTM S: one dataset, 15 min each (under 2 h on 2 cores)
benchmark: $(STAMP)
	$(VENV)/bin/ropedreamer benchmark --out runs/benchmark --workers 2

# plant one-line bugs in a copy of the tree; each must make the tests named for it fail (not CI, ~5 min)
plant-bugs: $(STAMP)
	$(PY) tools/plant_bugs.py

clean:
	rm -rf demo_out demo_plan_out demo_offline .pytest_cache ros2_ws/build ros2_ws/install ros2_ws/log
