# formclosure_ros: venv from PyPI (ROS 2 Jazzy wheels), colcon build, tests, demo, benchmark.
SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c

VENV := $(CURDIR)/.venv
PY := $(VENV)/bin/python
VENV_STAMP := $(VENV)/.formclosure-venv-stamp
BUILD_STAMP := $(CURDIR)/install/.formclosure-build-stamp

# colcon and cmake find the ROS wheels through the venv prefix.
ROS_ENV := export PATH="$(VENV)/bin:$$PATH" AMENT_PREFIX_PATH="$(VENV)" CMAKE_PREFIX_PATH="$(VENV)"
# colcon's setup.bash fails under `set -u`; it is sourced in the recipe's own shell.
SOURCE_INSTALL := $(ROS_ENV); set +u; source $(CURDIR)/install/setup.bash

SOURCES := package.xml setup.py setup.cfg resource/formclosure_ros \
	$(wildcard config/*.yaml config/*.rviz launch/* meshes/* hands/*) $(shell find formclosure_ros -name '*.py' -o -name '*.c' 2>/dev/null) \
	formclosure_interfaces/package.xml formclosure_interfaces/CMakeLists.txt $(wildcard formclosure_interfaces/srv/*.srv formclosure_interfaces/msg/*.msg formclosure_interfaces/action/*.action)

.PHONY: venv build test demo benchmark figure clean

venv: $(VENV_STAMP)

# The pinned pip goes in first (python3 -m venv brings pip 23, twice as slow on these pins).
# The editable install puts formclosure-plan, grasp_planner_node, ... into .venv/bin.
$(VENV_STAMP): requirements.txt tools/patch_ros_cmake.py setup.py setup.cfg formclosure_ros/solver/_ray_lp.c
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q $(shell grep '^pip==' requirements.txt)
	$(PY) -m pip install -q -r requirements.txt
	$(PY) tools/patch_ros_cmake.py
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	touch $@

build: $(BUILD_STAMP)

$(BUILD_STAMP): $(VENV_STAMP) $(SOURCES)
	$(ROS_ENV); colcon build --paths . formclosure_interfaces \
		--cmake-args -G Ninja -DBUILD_TESTING=OFF -DPython3_EXECUTABLE=$(PY)
	touch $@

test: build
	$(SOURCE_INSTALL); rc=0; $(PY) -m pytest test/ -q || rc=$$?; \
	if [ $$rc -eq 5 ]; then echo 'make test: pytest collected no tests' >&2; rc=1; fi; exit $$rc

demo: build
	$(SOURCE_INSTALL); $(PY) -m formclosure_ros.ros.demo

benchmark: build
	$(SOURCE_INSTALL); $(PY) -m formclosure_ros.benchmarks.benchmark

# The README's picture, headless (matplotlib's Agg canvas): no ROS, the venv's library.
figure: venv
	$(PY) tools/readme_figure.py docs/images/ranked-grasp.png docs/images/hand-grasp.png

clean:
	rm -rf build install log .pytest_cache *.egg-info benchmark_results.json
	find . -path ./.venv -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +
