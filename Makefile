# moirl_ros: `make demo` sets up and runs the teaching-loop demo; `make test` sets up and tests.
# Setup is a chain of stamped steps: a step that fails leaves no stamp, names itself, and runs
# again on the next `make`, so a broken venv is repaired instead of trusted.

SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -c
.DEFAULT_GOAL := help

PYTHON ?= python3
CXX ?= g++
VENV := .venv
VPY := $(VENV)/bin/python
INSTALL := install
STAMPS := $(VENV)/.moirl-stamps
MSG_FILES := $(wildcard msg_defs/msg/*.msg) msg_defs/CMakeLists.txt msg_defs/package.xml
NATIVE_FILES := $(wildcard moirl_ros/native/*.cpp moirl_ros/native/*.hpp)
PY_BUILD_FILES := setup.py setup.cfg package.xml $(wildcard config/*.yaml) $(wildcard launch/*.launch.py)
# Each run of make picks its own DDS domain and never leaves the host.
ROS_ENV := ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
PYTEST_ARGS ?= -q
CHROMIUM ?= /usr/bin/chromium

# $(call step,NAME,COMMANDS): run COMMANDS; on failure stop make with the step's name.
define step
	@echo "==> $(1)"
	@( $(2) ) || { echo "*** moirl_ros setup failed at step '$(1)' (rerun make to retry)" >&2; \
	  exit 1; }
endef

.PHONY: help setup demo teach test bench lint clean distclean lock

help:
	@echo "make demo   set up (first run only) and run the teaching-loop demo"
	@echo "make teach  set up (first run only) and teach the robot in the browser"
	@echo "make test   set up (first run only) and run the test suite"
	@echo "make bench  run every benchmark under bench/ and print its figures"
	@echo "make lint   run ament_flake8 over the Python (also a test of make test)"
	@echo "make clean  remove build/ install/ log/; make distclean also removes .venv"

setup: $(STAMPS)/workspace

$(STAMPS)/toolchain: tools/check_toolchain.py
	$(call step,check toolchain,$(PYTHON) tools/check_toolchain.py $(CXX) && mkdir -p $(STAMPS) && touch $@)

$(STAMPS)/venv: $(STAMPS)/toolchain
	$(call step,create venv $(VENV),$(PYTHON) -m venv $(VENV) && mkdir -p $(STAMPS) && touch $@)

$(STAMPS)/deps: requirements.txt $(STAMPS)/venv
	$(call step,install pinned dependencies (pip),\
	  $(VPY) -m pip install --disable-pip-version-check -q -r requirements.txt && touch $@)

$(STAMPS)/wheel-fixes: tools/fix_ros_wheels.py $(STAMPS)/deps
	$(call step,fix ROS wheel CMake exports,$(VPY) tools/fix_ros_wheels.py && touch $@)

$(STAMPS)/colcon: $(STAMPS)/wheel-fixes $(MSG_FILES) $(PY_BUILD_FILES) $(NATIVE_FILES)
	$(call step,colcon build (moirl_msgs and moirl_ros),\
	  mkdir -p log && source $(VENV)/bin/activate && export AMENT_PREFIX_PATH=$$VIRTUAL_ENV && \
	  colcon build --symlink-install --base-paths . msg_defs --install-base $(INSTALL) \
	    --event-handlers console_cohesion- summary+ > log/colcon-build.txt 2>&1 \
	    || { tail -n 40 log/colcon-build.txt >&2; exit 1; }; \
	  touch $@)

$(STAMPS)/workspace: $(STAMPS)/colcon tools/link_workspace.py
	$(call step,install console scripts and link the workspace,\
	  $(VPY) -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation -e . \
	  && $(VPY) tools/link_workspace.py $(INSTALL) && touch $@)

demo: setup
	@$(ROS_ENV) $(VPY) -m moirl_ros.teaching_demo

teach: setup
	@$(ROS_ENV) $(VPY) -m moirl_ros.teach.run

# The page's tests drive Debian's chromium (Playwright cannot download a browser here).
$(STAMPS)/browser: $(STAMPS)/venv
	$(call step,install Debian's chromium for the page's tests,\
	  if [ -x $(CHROMIUM) ]; then :; \
	  elif [ "$$(id -u)" = 0 ]; then mkdir -p log && \
	    { apt-get install -y -q chromium > log/apt-chromium.txt 2>&1 || \
	      { apt-get update -q >> log/apt-chromium.txt 2>&1 && \
	        apt-get install -y -q chromium >> log/apt-chromium.txt 2>&1; }; } \
	    || { tail -n 20 log/apt-chromium.txt >&2; exit 1; }; \
	  else echo "chromium is missing: sudo apt-get install chromium (or CHROMIUM=path)" >&2; \
	    exit 1; fi && touch $@)

# pytest's exit 5 (no tests collected) is a failure: it means collection broke.
test: setup $(STAMPS)/browser
	@MOIRL_CHROMIUM=$(CHROMIUM) $(ROS_ENV) $(VPY) -m pytest $(PYTEST_ARGS) test; status=$$?; \
	  if [ $$status -eq 5 ]; then echo "make test: pytest collected no tests" >&2; exit 1; fi; \
	  exit $$status

bench: setup
	@for b in bench/*.py; do echo "== $$b"; $(ROS_ENV) $(VPY) $$b || exit 1; done

lock: $(STAMPS)/venv
	$(VPY) -m pip install -q --dry-run --ignore-installed --report $(VENV)/lock-report.json \
	  -r requirements.in
	$(VPY) tools/write_lock.py $(VENV)/lock-report.json requirements.txt

# ament_flake8 as colcon test runs it (test/test_flake8.py, part of make test, runs the same).
lint: $(STAMPS)/workspace
	$(VENV)/bin/ament_flake8 moirl_ros sim_bridge test bench tools launch setup.py

clean:
	rm -rf build install log

distclean: clean
	rm -rf $(VENV)
