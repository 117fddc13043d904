# cspr — the two set-up commands are `make run` and `make test`.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.installed
CC ?= cc
CORE := backend/core
CORE_SRC := $(wildcard $(CORE)/src/*.c)
CORE_HDR := $(wildcard $(CORE)/include/cspr/*.h $(CORE)/src/*.h)
CFLAGS_COMMON := -std=c11 -D_POSIX_C_SOURCE=200809L -Wall -Wextra -Werror -I$(CORE)/include -I$(CORE)/src
BUILD := build/c

.PHONY: all venv build run test test-c test-c-asan test-py bench lint clean demo

all: build

# Create the virtual environment and install cspr (the C core is built as the extension cspr._core).
$(STAMP): requirements.txt requirements-dev.txt pyproject.toml setup.py
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found (cspr needs Python 3.11)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --disable-pip-version-check -r requirements-dev.txt
	@touch $@

venv: $(STAMP)

# Re-run the install whenever C sources change.
$(VENV)/.built: $(STAMP) $(CORE_SRC) $(CORE_HDR) $(CORE)/python/core_module.c
	$(PIP) install --quiet --disable-pip-version-check --no-build-isolation --no-deps -e .
	@touch $@

build: $(VENV)/.built

# --- C tests: the plain build and the sanitizer build (ASan + UBSan) -------------------------
$(BUILD)/test_core: $(CORE_SRC) $(CORE_HDR) $(wildcard $(CORE)/tests/*.c $(CORE)/tests/*.h)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS_COMMON) -O2 -o $@ $(CORE_SRC) $(CORE)/tests/*.c -lm

$(BUILD)/test_core_asan: $(CORE_SRC) $(CORE_HDR) $(wildcard $(CORE)/tests/*.c $(CORE)/tests/*.h)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS_COMMON) -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined \
	    -fno-sanitize-recover=all -o $@ $(CORE_SRC) $(CORE)/tests/*.c -lm

test-c: $(BUILD)/test_core
	$(BUILD)/test_core

test-c-asan: $(BUILD)/test_core_asan
	ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 $(BUILD)/test_core_asan

test-py: build
	$(PY) -m pytest -q

test: test-c test-c-asan test-py

lint: build
	$(VENV)/bin/ruff check backend tests bench
	$(VENV)/bin/ruff format --check backend tests bench

bench: build
	$(PY) bench/bench_td.py

# The simulated robot and services arrive with issues #3-#5; until then `make run` builds everything and
# runs the tension distribution on the paper's Fig. 1 case.
run: build
	$(VENV)/bin/cspr td --robot cogiro --pose 1 3 2.5 15 35 25 --deg --mass 40.9 --tmin 10 --tmax 1000 \
	    --plot out/fig1_polygon.png
	@echo "Fig. 1 polygon written to out/fig1_polygon.png"

clean:
	rm -rf build $(VENV) backend/*.egg-info backend/cspr/*.so
