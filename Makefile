# grove: two commands do everything on a fresh Debian machine.
#   make run   - installs what it needs, builds, renders an AO image of the embedded scene and
#                prints the benchmark table (CUDA when a GPU is present, else the CPU backend)
#   make test  - installs what it needs, builds, runs every test
#   make deps  - only the installs: Debian packages, then the Python venv (.venv) for the study tools
BUILD ?= build
JOBS ?= $(shell nproc 2>/dev/null || echo 2)
APT_PACKAGES = cmake ninja-build g++ pkg-config libtbb-dev libfmt-dev nlohmann-json3-dev libcli11-dev \
               libtinyobjloader-dev libstb-dev liblzma-dev libgtest-dev libtomlplusplus-dev python3 python3-venv \
               python3-dev
SUDO = $(shell [ "$$(id -u)" = 0 ] || echo sudo)
# The study tools (bench/grove_study: statistics, results checker, report) and their tests, and
# the Python package (python/: the module grove._grove is built with nanobind against this venv,
# and its tests use hypothesis).
PYTHON ?= python3
VENV = $(CURDIR)/.venv
PY_PACKAGES = numpy scipy matplotlib pytest jsonschema nanobind hypothesis
PY_MODULES = numpy, scipy, matplotlib, pytest, jsonschema, nanobind, hypothesis

.PHONY: deps apt-deps python-deps build run test bench clean

deps: apt-deps python-deps

apt-deps:
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then echo "installing:$$missing"; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $$missing; fi

python-deps: apt-deps
	@if ! $(VENV)/bin/python3 -c "import $(PY_MODULES)" 2>/dev/null; then \
	  echo "python: installing $(PY_PACKAGES) into $(VENV)"; \
	  $(PYTHON) -m venv $(VENV) && \
	  $(VENV)/bin/python3 -m pip install -q --disable-pip-version-check $(PY_PACKAGES); fi

# Configured again when this file changes; the venv comes first (nanobind, for grove._grove).
$(BUILD)/build.ninja: Makefile | python-deps
	cmake -S . -B $(BUILD) -G Ninja -DCMAKE_BUILD_TYPE=Release -DGROVE_PYTHON=$(VENV)/bin/python3 \
	  -DGROVE_PYTHON_MODULE=ON
	@touch $@

build: apt-deps $(BUILD)/build.ninja
	ninja -C $(BUILD) -j$(JOBS)

run: build
	./$(BUILD)/grove render --mode ao --view 0 -o grove-ao.png
	./$(BUILD)/grove bench --json grove-bench.json

test: python-deps build
	cd $(BUILD) && ctest --output-on-failure -j$(JOBS)

clean:
	rm -rf $(BUILD)
