# Two commands do all set-up on a fresh Debian 12 / Python 3.11 machine:
#   make demo   - closed-loop run of the stack (see README)
#   make test   - the test suite (what CI runs)
SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
PREFIX := $(CURDIR)/install/dmpc_pitch
# DDS stays on loopback, on a domain of our own
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 42
export AMENT_PREFIX_PATH := $(PREFIX):$(CURDIR)/$(VENV)
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)
export MPLBACKEND := Agg
export OPENBLAS_NUM_THREADS ?= 1

SOURCES := $(shell find dmpc_pitch -name '*.py') setup.py setup.cfg package.xml $(wildcard config/*.yaml launch/*.py layouts/*)

.PHONY: demo test test-load check mutations lint reproduce bench install clean browser

# the suite on two test processes (pytest-xdist, one file per process at a time), then the
# tests that must run alone (pytest marker serial: a real-time loop pinned to one CPU, busy
# processes); each worker holds a ROS domain of its own (test/conftest.py)
PARALLEL := -n 2 --dist loadfile
# the serial part collects only the files that mark tests serial (collecting every file costs
# each pytest process about 5 s of CPU, 15 s beside four busy processes)
SERIAL_FILES = $(shell grep -l "mark\.serial" test/test_*.py)
# every full run lists its slowest tests, so each CI log says where the time went
DURATIONS := --durations=25
# the quick tier (make check): the ROS-free tests and one graph smoke test per law;
# test/mutations.py reads this list
QUICK := test/test_architecture.py test/test_core_blocks.py test/test_dmpc.py test/test_laws.py \
	test/test_telemetry.py test/test_telemetry_rate.py test/test_supervisor.py test/test_closed_loop.py \
	test/test_batch.py test/test_body_nonlinear.py test/test_metrics.py test/test_margins.py \
	test/test_msgs.py test/test_analysis_log.py test/test_flight_logs.py test/test_bag_sequence.py \
	test/test_realtime_rules.py test/test_tune_batch.py test/test_bag_writer.py test/test_estimator.py \
	test/test_sensor_noise.py test/test_tick_grid.py test/test_reference_shaper.py \
	test/test_graph.py::test_step_through_the_graph_reaches_the_reference_and_equals_offline

$(VENV)/.deps: requirements.txt
	$(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -r requirements.txt
	touch $@

# colcon builds the ros2-run layout (install/dmpc_pitch/lib/dmpc_pitch/<exe>, share/, index);
# --symlink-install keeps the sources live. pip -e makes the package importable in the venv.
install/.built: $(VENV)/.deps $(SOURCES)
	$(VPY) -m pip install -q --no-deps --no-build-isolation -e .
	$(VENV)/bin/colcon --log-base log build --symlink-install --base-paths . \
	    --build-base build --install-base install 2>&1 | tail -3
	@# bytecode written once here: every node process would otherwise compile the package
	@# again at its start (PYTHONDONTWRITEBYTECODE, set on some machines, stops Python doing it)
	$(VPY) -m compileall -q -j 0 dmpc_pitch
	touch $@

install: install/.built

demo: install
	$(VENV)/bin/dmpc-pitch demo

# headless Chromium for the browser test of the HTML report (Debian's package; skipped there
# with the reason if it cannot be installed)
browser:
	@if [ ! -x /usr/bin/chromium ]; then \
	    echo "installing chromium (apt-get) for the browser tests"; \
	    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } \
	        || echo "chromium could not be installed: the browser tests will skip"; \
	fi

test: install browser
	$(VENV)/bin/ruff check .
	$(VPY) -m pytest -q $(DURATIONS) $(PARALLEL) -m "not serial"
	$(VPY) -m pytest -q $(DURATIONS) -m serial $(SERIAL_FILES)

# the edit loop: lint, the core's tests and a graph smoke test (about a minute)
check: install
	$(VENV)/bin/ruff check .
	$(VPY) -m pytest -q $(PARALLEL) $(QUICK)

# plant known bugs one at a time and show which quick-tier tests catch each
mutations: install
	$(VPY) test/mutations.py

# the suite beside LOAD busy processes (default 4: two per core on two cores), started and
# ended by the load wrapper itself (each also ends by itself after 2 h)
LOAD ?= 4
test-load: install browser
	$(VENV)/bin/ruff check .
	$(VPY) -m dmpc_pitch.bench.load $(LOAD) -- $(VPY) -m pytest -q $(DURATIONS) $(PARALLEL) -m "not serial"
	$(VPY) -m dmpc_pitch.bench.load $(LOAD) -- $(VPY) -m pytest -q $(DURATIONS) -m serial $(SERIAL_FILES)

lint: $(VENV)/.deps
	$(VENV)/bin/ruff check .

reproduce: install
	$(VENV)/bin/dmpc-pitch reproduce

bench: install
	$(VENV)/bin/dmpc-pitch bench

clean:
	rm -rf build install log
