# One-command set-up: `make demo` and `make test` create .venv on first use and install everything.
SHELL   := /bin/bash
PYTHON  ?= python3
VENV    := .venv
PY      := $(VENV)/bin/python
PIP     := $(PY) -m pip
DATA_DB := data/default_cora_synthetic.db

# Never beyond this machine: every ROS process started from here discovers on localhost only, in a
# domain of its own (tests give each test a domain of its own on top of this).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 57
export RMW_IMPLEMENTATION := rmw_fastrtps_cpp
export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)
# Bytecode cached under the venv, never in the tree: every process of the suite and the demos
# (hundreds of command-line and node starts) then loads compiled modules, as an installed
# package does, instead of compiling ours anew (0.14 s a start here).
export PYTHONPYCACHEPREFIX := $(CURDIR)/$(VENV)/pycache
export PYTHONDONTWRITEBYTECODE :=

.PHONY: all venv msgs data demo test typecheck bench bench-ingest bench-ros bench-big bench-latency bench-grids bench-start report lint clean test-quick fuzz soak soak-short soak-campaign faults reliability archive-race

all: demo

$(VENV)/.stamp-deps: requirements.txt requirements-ros.txt setup.py setup.cfg
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --disable-pip-version-check -r requirements.txt -r requirements-ros.txt 2>&1 \
	  | grep -v "^WARNING: Location 'file:" ; test $${PIPESTATUS[0]} -eq 0
	$(PIP) install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $@

# The wheels the package's install_requires need, for the wheel-install test (it runs in a
# network namespace of its own, so pip cannot reach the index there).
$(VENV)/.stamp-wheelhouse: $(VENV)/.stamp-deps scripts/wheelhouse.py setup.py
	$(PY) scripts/wheelhouse.py $(VENV)/wheelhouse
	touch $@

$(VENV)/.stamp-msgs: $(VENV)/.stamp-deps scripts/build_interfaces.sh $(wildcard msg_defs/ocean_current_msgs/*.txt msg_defs/ocean_current_msgs/*.xml msg_defs/ocean_current_msgs/srv/*.srv)
	bash scripts/build_interfaces.sh $(VENV)
	touch $@

venv: $(VENV)/.stamp-msgs $(VENV)/.stamp-wheelhouse

msgs: $(VENV)/.stamp-msgs

$(DATA_DB): $(VENV)/.stamp-deps data/make_default_dataset.py ocean_current_core/default_data.py ocean_current_core/store/schema.py
	rm -f $(DATA_DB) $(DATA_DB)-wal $(DATA_DB)-shm data/cora_synthetic_*.nc
	$(PY) data/make_default_dataset.py data

data: $(DATA_DB)

demo: venv data
	scripts/isolated.sh $(PY) -m ocean_current_ros.demo --db $(DATA_DB) --out out/demo

# Nothing written into the tree: no .pytest_cache (-p no:cacheprovider), no .hypothesis (the
# conftest's profile), the reliability slices' figures in pytest's temporary folder. Two
# pytest-xdist workers, each test file on one worker (its module fixtures built once; ROS tests
# in domains of their worker's own); PYTEST_WORKERS=0 runs the suite in one process.
PYTEST_WORKERS ?= 2
test: venv data typecheck
	scripts/isolated.sh $(PY) -m pytest -q -p no:cacheprovider -n $(PYTEST_WORKERS) --dist loadfile tests

# The in-process tests only (no process started, none of more than a few seconds): about a minute.
test-quick: venv data
	$(PY) -m pytest -q -p no:cacheprovider -m "not slow" tests

typecheck: venv
	$(VENV)/bin/mypy

# The benchmarks live in benchmarks/ (never installed); run from here, the checkout's root.
bench: venv data
	$(PY) -m benchmarks.bench_ingest
	$(PY) -m benchmarks.bench

bench-ingest: venv
	$(PY) -m benchmarks.bench_ingest

# The global 1/12 degree archives are generated once (a few GB, never committed, under out/).
# Then, side by side in one run (benchmarks.bench_side): the batch of every method against its
# read-only floor and xarray's Dataset.interp, which runs from a scratch venv of its own
# (out/xarray-venv, from PyPI, the project's numpy/scipy/zarr/dask versions; never a dependency
# of this project), and command start.
XARRAY_VENV := out/xarray-venv
bench-big: venv
	$(PY) scripts/make_big_archive.py out/bench-big
	scripts/isolated.sh $(PY) -m benchmarks.bench_big out/bench-big
	scripts/isolated.sh $(PY) -m benchmarks.bench_batch out/bench-big
	scripts/isolated.sh $(PY) -m benchmarks.bench_ros --db out/bench-big/own.zarr --fleet 10 --route
	test -x $(XARRAY_VENV)/bin/python || $(PYTHON) -m venv $(XARRAY_VENV)
	$(XARRAY_VENV)/bin/pip install --quiet --disable-pip-version-check xarray==2026.9.0 \
	  numpy==2.4.6 scipy==1.17.1 zarr==3.1.6 dask==2026.8.0 2>&1 \
	  | grep -v "^WARNING: Location 'file:" ; test $${PIPESTATUS[0]} -eq 0
	$(PY) -m benchmarks.bench_side out/bench-big --xarray-python $(XARRAY_VENV)/bin/python

# Model grids against regular ones and against OpenDrift's ROMS reader, which is installed into a
# scratch venv of its own (out/opendrift-venv, from PyPI; never a dependency of this project).
OPENDRIFT_VENV := out/opendrift-venv
# Reads that hide latency: a cold geoChunked tile over a delaying loopback server (issue 23).
bench-latency: venv
	$(PY) -m benchmarks.bench_latency out/bench-latency

bench-grids: venv data
	test -x $(OPENDRIFT_VENV)/bin/python || $(PYTHON) -m venv $(OPENDRIFT_VENV)
	$(OPENDRIFT_VENV)/bin/pip install --quiet --disable-pip-version-check opendrift==1.14.12 2>&1 \
	  | grep -v "^WARNING: Location 'file:" ; test $${PIPESTATUS[0]} -eq 0
	$(PY) -m benchmarks.bench_grids --opendrift-python $(OPENDRIFT_VENV)/bin/python

# Command start: --version, --help, a point on SQLite and on an archive, against importing numpy.
bench-start: venv data
	$(PY) -m benchmarks.bench_start

bench-ros: venv data
	scripts/isolated.sh $(PY) -m benchmarks.bench_ros --db $(DATA_DB)
	scripts/isolated.sh $(PY) -m benchmarks.bench_ros --db $(DATA_DB) --fleet 10

# Reliability campaigns (issue 14), each bounded and deterministic from OCEAN_CURRENT_FUZZ_SEED;
# `make test` runs a short slice of each (its figures in a temporary folder). Figures in
# out/reliability/*.json.
RELIABILITY_OUT := $(CURDIR)/out/reliability
FUZZ_CASES ?= 10000
FUZZ_REQUESTS ?= 3000
FUZZ_NODE ?= 3000
SOAK_S ?= 190
SOAK_RATE ?= 1000
SOAK_RESULTS ?= out/soak-results.txt
FAULT_REPEAT ?= 10

fuzz: venv data
	rm -f out/reliability/fuzz_requests.json
	OCEAN_CURRENT_RELIABILITY_OUT=$(RELIABILITY_OUT) \
	  OCEAN_CURRENT_FUZZ_CASES=$(FUZZ_CASES) OCEAN_CURRENT_FUZZ_REQUESTS=$(FUZZ_REQUESTS) \
	  OCEAN_CURRENT_FUZZ_NODE=$(FUZZ_NODE) \
	  scripts/isolated.sh $(PY) -m pytest -q -s -p no:cacheprovider --timeout=3000 tests/readers/test_fuzz_netcdf.py tests/apps/test_fuzz_requests.py

# The soak (issue 24): the node and a client in two processes, 1 kHz poses, a parameter change
# every 10 s, a point call every 500 poses; per-hop counts per second printed at the end.
soak: venv data
	OCEAN_CURRENT_SOAK_S=$(SOAK_S) OCEAN_CURRENT_SOAK_RATE=$(SOAK_RATE) OCEAN_CURRENT_SOAK_CHANGE_S=10 \
	  OCEAN_CURRENT_SOAK_POINT_EVERY=500 \
	  scripts/isolated.sh $(PY) -m pytest -q -s -p no:cacheprovider --timeout=3000 tests/ros/test_soak.py

soak-short:
	$(MAKE) soak SOAK_S=60

# 20 soaks in a row, every second one beside a process keeping one core busy (about 75 min);
# one summary line per run appended to $(SOAK_RESULTS).
soak-campaign: venv data
	mkdir -p $(dir $(SOAK_RESULTS))
	PY=$(PY) SOAK_S=$(SOAK_S) SOAK_RATE=$(SOAK_RATE) scripts/isolated.sh scripts/soak_campaign.sh $(abspath $(SOAK_RESULTS)) 20

faults: venv data
	rm -f out/reliability/faults.json
	OCEAN_CURRENT_RELIABILITY_OUT=$(RELIABILITY_OUT) OCEAN_CURRENT_FAULT_REPEAT=$(FAULT_REPEAT) \
	  scripts/isolated.sh $(PY) -m pytest -q -s -p no:cacheprovider --timeout=3000 tests/ros/test_faults.py

reliability: fuzz soak faults

# Concurrent archive writers (issue 20): ARCHIVE_PAIRS pairs each of ingest vs ingest, create vs
# create and replace vs ingest, two real processes a pair; figures in out/reliability/.
ARCHIVE_PAIRS ?= 50
archive-race: venv
	rm -f out/reliability/archive_race.json
	OCEAN_CURRENT_RELIABILITY_OUT=$(RELIABILITY_OUT) OCEAN_CURRENT_ARCHIVE_PAIRS=$(ARCHIVE_PAIRS) \
	  $(PY) -m pytest -q -s -p no:cacheprovider --timeout=6000 tests/archive/test_archive_writers.py

report: venv data
	$(VENV)/bin/ocean-current report --db $(DATA_DB) --out out/report

clean:
	rm -rf out build install log .pytest_cache .hypothesis

lint: venv
	$(VENV)/bin/ruff check ocean_current_core ocean_current_ros tests data scripts benchmarks
