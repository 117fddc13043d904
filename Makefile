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

.PHONY: all venv build run test soak screenshots test-c test-c-asan test-py test-console console chromium system-deps bench lint clean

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

# The core's sources are compiled once per variant and linked into every test binary (compiling them into each of
# the ten binaries again took two of the CI run's minutes).
ASAN_FLAGS := -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all
CORE_OBJ := $(patsubst $(CORE)/src/%.c,$(BUILD)/obj/%.o,$(CORE_SRC))
CORE_OBJ_ASAN := $(patsubst $(CORE)/src/%.c,$(BUILD)/obj_asan/%.o,$(CORE_SRC))
.SECONDARY: $(CORE_OBJ) $(CORE_OBJ_ASAN) # kept between runs (make deletes a pattern rule's intermediates)

$(BUILD)/obj/%.o: $(CORE)/src/%.c $(CORE_HDR)
	@mkdir -p $(@D)
	$(CC) $(CFLAGS_COMMON) -O2 -c -o $@ $<

$(BUILD)/obj_asan/%.o: $(CORE)/src/%.c $(CORE_HDR)
	@mkdir -p $(@D)
	$(CC) $(CFLAGS_COMMON) $(ASAN_FLAGS) -c -o $@ $<

$(BUILD)/test_%: $(CORE)/tests/test_%.c $(CORE)/tests/test_support.h $(CORE_OBJ) $(CORE_HDR)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS_COMMON) -O2 -o $@ $< $(CORE_OBJ) -lm -lpthread

$(BUILD)/test_%_asan: $(CORE)/tests/test_%.c $(CORE)/tests/test_support.h $(CORE_OBJ_ASAN) $(CORE_HDR)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS_COMMON) $(ASAN_FLAGS) -o $@ $< $(CORE_OBJ_ASAN) -lm -lpthread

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

# --- the operator console (frontend/, TypeScript + React + Vite) --------------------------------------------------
# npm ci when the lock changes, a build when a source changes (stamp files); offline afterwards. The job service
# serves frontend/dist at `/`.
CONSOLE := frontend
CONSOLE_SRC := $(shell find $(CONSOLE)/src -type f 2>/dev/null) $(CONSOLE)/index.html $(CONSOLE)/vite.config.ts \
    $(CONSOLE)/tsconfig.json
$(CONSOLE)/node_modules/.stamp: $(CONSOLE)/package.json $(CONSOLE)/package-lock.json
	@command -v npm >/dev/null || { echo "error: npm not found (the console needs Node.js 20 and npm)"; exit 1; }
	cd $(CONSOLE) && npm ci --no-audit --no-fund
	@touch $@
$(CONSOLE)/dist/.stamp: $(CONSOLE)/node_modules/.stamp $(CONSOLE_SRC)
	cd $(CONSOLE) && npm run --silent build
	@touch $@
console: $(CONSOLE)/dist/.stamp

# the console's unit tests (vitest)
test-console: $(CONSOLE)/node_modules/.stamp
	cd $(CONSOLE) && npx vitest run

# Debian's Chromium for the browser tests (tests/browser, Playwright drives it; never `playwright install`)
chromium:
	@if ! command -v chromium >/dev/null; then \
	    echo "installing Debian's chromium (the console's browser tests drive it)"; \
	    DEBIAN_FRONTEND=noninteractive $(APT_GET) install -y --no-install-recommends chromium \
	    || { DEBIAN_FRONTEND=noninteractive $(APT_GET) update && \
	         DEBIAN_FRONTEND=noninteractive $(APT_GET) install -y --no-install-recommends chromium; }; \
	fi

test-py: build system-deps console chromium
	$(PY) -m pytest -q --durations=15

test: test-c test-c-asan test-console test-py

# Refresh the screenshots the docs show (docs/img/console-*.png, viewer*.png) from the browser tests.
screenshots: build system-deps console chromium
	CSPR_TEST_DOC_SCREENSHOTS=1 $(PY) -m pytest -q tests/browser tests/test_viz_browser.py

# `make soak`: the fault-injection soak (docs/operations.md): SOAK_S seconds of faults (default 180), then a bounded
# drain; its last line is the JSON result, also written to out/soak.json. Loopback only; stops by itself.
SOAK_S ?= 180
SOAK_SEED ?= 1
soak: build system-deps
	$(PY) -m cspr.soak --seconds $(SOAK_S) --seed $(SOAK_SEED) --out out/soak.json

lint: build
	$(VENV)/bin/ruff check backend tests bench
	$(VENV)/bin/ruff format --check backend tests bench

bench: build system-deps
	$(PY) bench/bench_td.py
	$(PY) bench/bench_control.py
	$(PY) bench/control_margins.py --out out/control_margins.png
	$(PY) bench/control_oscillation.py --out out/control_oscillation.png
	$(PY) bench/bench_messages.py
	$(PY) bench/bench_bus.py
	$(PY) bench/bench_jobs.py
	$(PY) bench/bench_estop.py --json out/bench_estop.json
	$(MAKE) console chromium
	$(PY) bench/bench_console.py
	$(PY) bench/bench_viz.py
	$(PY) bench/bench_drives.py

# `make run`: build, reproduce the paper's Fig. 1 and Table I (plots in out/), then run the simulated CoGiRo's
# control service on the Zenoh bus, the job service (REST API) and the live 3D view on 127.0.0.1 until Ctrl-C.
CSPR_PORT ?= 7447
CSPR_API_PORT ?= 8000
CSPR_VIZ_PORT ?= 8080
run: build console
	$(VENV)/bin/cspr td --robot cogiro --pose 1 3 2.5 15 35 25 --deg --mass 40.9 --tmin 10 --tmax 1000 \
	    --plot out/fig1_polygon.png
	$(VENV)/bin/cspr simulate --scenario table1 --out out/table1
	@mkdir -p var
	@test -s var/operator.token || $(VENV)/bin/cspr token create --role operator --name make-run > var/operator.token
	@echo
	@echo "Results:        out/fig1_polygon.png, out/table1/{summary.json,log.csv,tensions.png,tracking_error.png,td_margin.png}"
	@echo "Control service: robot 'cogiro-1' on the Zenoh bus at tcp/127.0.0.1:$(CSPR_PORT) (peer, loopback only)"
	@echo "                 cspr/cogiro-1/{telemetry,state,events,cmd/<verb>}; try: .venv/bin/cspr bus state cogiro-1 --connect tcp/127.0.0.1:$(CSPR_PORT)"
	@echo "Console:         http://127.0.0.1:$(CSPR_API_PORT)/ (sign in with the token in var/operator.token)"
	@echo "Job service:     http://127.0.0.1:$(CSPR_API_PORT)/docs (OpenAPI), http://127.0.0.1:$(CSPR_API_PORT)/api/v1/robots"
	@echo "                 operator token in var/operator.token (send as 'Authorization: Bearer <token>')"
	@echo "3D view:         http://127.0.0.1:$(CSPR_VIZ_PORT)/ (viser; if the port is busy it takes the next one: see its 'cspr viewer:' line)"
	@echo "Ctrl-C stops all three."
	@$(VENV)/bin/cspr core --robot cogiro --robot-id cogiro-1 --listen tcp/127.0.0.1:$(CSPR_PORT) & C=$$!; \
	  CSPR_API_ZENOH_CONNECT=tcp/127.0.0.1:$(CSPR_PORT) CSPR_VIZ_PORT=$(CSPR_VIZ_PORT) $(VENV)/bin/cspr api --port $(CSPR_API_PORT) & A=$$!; \
	  CSPR_API_PORT=$(CSPR_API_PORT) $(VENV)/bin/cspr viz --port $(CSPR_VIZ_PORT) --connect tcp/127.0.0.1:$(CSPR_PORT) & V=$$!; \
	  trap '' INT; trap 'kill -TERM $$C $$A $$V 2>/dev/null' TERM; \
	  wait $$C; wait $$A; wait $$V; true

clean:
	rm -rf build $(VENV) backend/*.egg-info backend/cspr/*.so
