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

.PHONY: all venv build run test test-c test-c-asan test-py system-deps bench lint clean

all: build

# Create the virtual environment and install cspr (the C core is built as the extension cspr._core).
$(STAMP): requirements.txt requirements-dev.txt pyproject.toml setup.py
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found (cspr needs Python 3.11)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --disable-pip-version-check -r requirements-dev.txt
	@touch $@

venv: $(STAMP)

# Re-run the install whenever C sources change.
$(VENV)/.built: $(STAMP) $(CORE_SRC) $(CORE_HDR) $(wildcard $(CORE)/python/*.c)
	$(PIP) install --quiet --disable-pip-version-check --no-build-isolation --no-deps -e .
	@touch $@

build: $(VENV)/.built

# --- C tests: one binary per tests/test_*.c, plain build and sanitizer build (ASan + UBSan) ------------------
C_TESTS := $(patsubst $(CORE)/tests/%.c,%,$(wildcard $(CORE)/tests/test_*.c))
C_TEST_BINS := $(addprefix $(BUILD)/,$(C_TESTS))
C_TEST_ASAN_BINS := $(addsuffix _asan,$(C_TEST_BINS))

$(BUILD)/test_%: $(CORE)/tests/test_%.c $(CORE)/tests/test_support.h $(CORE_SRC) $(CORE_HDR)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS_COMMON) -O2 -o $@ $< $(CORE_SRC) -lm -lpthread

$(BUILD)/test_%_asan: $(CORE)/tests/test_%.c $(CORE)/tests/test_support.h $(CORE_SRC) $(CORE_HDR)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS_COMMON) -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined \
	    -fno-sanitize-recover=all -o $@ $< $(CORE_SRC) -lm -lpthread

test-c: $(C_TEST_BINS)
	@set -e; for t in $(C_TEST_BINS); do echo "== $$t"; $$t; done

test-c-asan: $(C_TEST_ASAN_BINS)
	@set -e; for t in $(C_TEST_ASAN_BINS); do echo "== $$t"; \
	    ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 $$t; done

# Debian packages the tests need, installed with apt-get when missing: PostgreSQL (the job service's plant
# database; the tests start a throw-away server of their own on 127.0.0.1).
APT_GET := $(if $(filter 0,$(shell id -u)),apt-get,sudo apt-get)
system-deps:
	@if ! ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; then \
	    echo "installing Debian's postgresql (the job-store tests run a real PostgreSQL server)"; \
	    DEBIAN_FRONTEND=noninteractive $(APT_GET) install -y --no-install-recommends postgresql \
	    || { DEBIAN_FRONTEND=noninteractive $(APT_GET) update && \
	         DEBIAN_FRONTEND=noninteractive $(APT_GET) install -y --no-install-recommends postgresql; }; \
	fi

test-py: build system-deps
	$(PY) -m pytest -q

test: test-c test-c-asan test-py

lint: build
	$(VENV)/bin/ruff check backend tests bench
	$(VENV)/bin/ruff format --check backend tests bench

bench: build system-deps
	$(PY) bench/bench_td.py
	$(PY) bench/bench_control.py
	$(PY) bench/bench_messages.py
	$(PY) bench/bench_bus.py
	$(PY) bench/bench_jobs.py

# `make run`: build, reproduce the paper's Fig. 1 and Table I (plots in out/), then run the simulated CoGiRo's
# control service on the Zenoh bus and the job service (REST API) on 127.0.0.1 until Ctrl-C.
CSPR_PORT ?= 7447
CSPR_API_PORT ?= 8000
run: build
	$(VENV)/bin/cspr td --robot cogiro --pose 1 3 2.5 15 35 25 --deg --mass 40.9 --tmin 10 --tmax 1000 \
	    --plot out/fig1_polygon.png
	$(VENV)/bin/cspr simulate --scenario table1 --out out/table1
	@mkdir -p var
	@test -s var/operator.token || $(VENV)/bin/cspr token create --role operator --name make-run > var/operator.token
	@echo
	@echo "Results:        out/fig1_polygon.png, out/table1/{summary.json,log.csv,tensions.png,tracking_error.png,td_margin.png}"
	@echo "Control service: robot 'cogiro-1' on the Zenoh bus at tcp/127.0.0.1:$(CSPR_PORT) (peer, loopback only)"
	@echo "                 cspr/cogiro-1/{telemetry,state,events,cmd/<verb>}; try: .venv/bin/cspr bus state cogiro-1 --connect tcp/127.0.0.1:$(CSPR_PORT)"
	@echo "Job service:     http://127.0.0.1:$(CSPR_API_PORT)/docs (OpenAPI), http://127.0.0.1:$(CSPR_API_PORT)/api/v1/robots"
	@echo "                 operator token in var/operator.token (send as 'Authorization: Bearer <token>')"
	@echo "Ctrl-C stops both."
	@$(VENV)/bin/cspr core --robot cogiro --robot-id cogiro-1 --listen tcp/127.0.0.1:$(CSPR_PORT) & C=$$!; \
	  CSPR_API_ZENOH_CONNECT=tcp/127.0.0.1:$(CSPR_PORT) $(VENV)/bin/cspr api --port $(CSPR_API_PORT) & A=$$!; \
	  trap '' INT; trap 'kill -TERM $$C $$A 2>/dev/null' TERM; \
	  wait $$C; wait $$A; true

clean:
	rm -rf build $(VENV) backend/*.egg-info backend/cspr/*.so
