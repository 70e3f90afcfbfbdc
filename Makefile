# flatcell: `make run` sets everything up and starts the app; `make test` runs every test.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PY_STAMP := $(VENV)/.installed
FE_STAMP := frontend/node_modules/.installed
FE_BUILD := frontend/dist/index.html
FE_SRC   := $(wildcard frontend/src/*.ts frontend/src/*.css) frontend/index.html frontend/vite.config.ts

export MUJOCO_GL ?= egl
# PYTHONDONTWRITEBYTECODE (set on some machines) makes every process compile its modules again,
# and every pytest process rewrite and compile the tests' asserts again (8 CPU-s of its 16 s
# collection): what make starts writes its bytecode.
unexport PYTHONDONTWRITEBYTECODE

.PHONY: setup run test checks checks-py test-py test-fe lint docs system browser postgres migrate build clean fuzz api-types api-types-check

setup: $(PY_STAMP) $(FE_BUILD)

# requirements.lock is the whole tree, pinned, so pip has nothing to resolve (--no-deps), and
# pip installs one package at a time: the lock goes in as two halves at once (every other line),
# then pip check fails the set-up if the lock misses a dependency. 71 s -> 37 s on 2 cores.
$(PY_STAMP): requirements.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	@half=$$(mktemp -d) && trap 'rm -rf "$$half"' EXIT && \
	grep -v '^#' requirements.lock | awk -v d="$$half" 'NF { print > (d "/" NR % 2) }' && \
	{ $(BIN)/pip install --quiet --no-deps -r "$$half/0" & a=$$!; \
	  $(BIN)/pip install --quiet --no-deps -r "$$half/1"; b=$$?; wait $$a && [ $$b -eq 0 ]; }
	$(BIN)/pip check
	$(BIN)/pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

$(FE_STAMP): frontend/package.json frontend/package-lock.json
	cd frontend && npm ci --no-audit --no-fund --loglevel=error
	touch $@

$(FE_BUILD): $(FE_STAMP) $(FE_SRC)
	cd frontend && npm run build --silent

build: $(FE_BUILD)

migrate: $(PY_STAMP)
	$(BIN)/flatcell db upgrade

run: setup migrate
	$(BIN)/flatcell bootstrap
	@echo ""
	@echo "  annotate:  http://$${FLATCELL_API_HOST:-127.0.0.1}:$${FLATCELL_API_PORT:-8000}/"
	@echo "  API docs:  http://$${FLATCELL_API_HOST:-127.0.0.1}:$${FLATCELL_API_PORT:-8000}/docs"
	@echo ""
	exec $(BIN)/flatcell up --workers 1

# The Debian packages the tests need, in one apt-get: Chromium for the browser tests
# (Playwright drives it; its own download is not used) and PostgreSQL's server binaries for the
# tests on a real PostgreSQL (they start a throwaway server on 127.0.0.1; no system service).
# `make browser` and `make postgres` are the same step.
system:
	@missing=""; \
	command -v chromium >/dev/null || missing="chromium"; \
	ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || missing="$$missing postgresql"; \
	if [ -n "$$missing" ]; then apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; fi

browser postgres: system

test-fe: $(FE_STAMP)
	cd frontend && npm test --silent

# pytest-xdist: PYTEST_WORKERS processes (4 on 2 cores: most of the slow tests wait on servers,
# workers and browsers), one test file to a process at a time (a file's module fixtures are
# shared by its tests), in collection order: tests/conftest.py puts the heavy files first, and
# --no-loadscope-reorder stops xdist from sorting the files by their number of tests instead.
# PYTEST_WORKERS=0 runs them in this process.
PYTEST_WORKERS ?= 4
# The plugins the tests use, by name: loaded from their entry points, pytest rewrites the asserts
# of each installed plugin's whole package (schemathesis, hypothesis, anyio: 360 modules), about
# 5 CPU-s of each process's 13 s collection on a fresh clone.
PYTEST_PLUGINS_USED := -p xdist.plugin -p xdist.looponfail -p pytest_timeout \
	-p _hypothesis_pytestplugin -p schemathesis.pytest.plugin
test-py: setup browser postgres
	PYTEST_DISABLE_PLUGIN_AUTOLOAD=1 $(BIN)/pytest $(PYTEST_PLUGINS_USED) \
		-n $(PYTEST_WORKERS) --dist loadfile --no-loadscope-reorder

# The frontend's API types (frontend/src/api-types.ts) are generated from the API's OpenAPI
# document (frontend/openapi.json, backend/openapi.py) by openapi-typescript
# (frontend/tools/api-typegen): `make api-types` writes both; api-types-check fails if stale.
api-types: $(PY_STAMP) $(FE_STAMP)
	$(BIN)/python -m backend.openapi frontend/openapi.json
	cd frontend && node tools/api-typegen/gen.mjs openapi.json src/api-types.ts

api-types-check: $(PY_STAMP) $(FE_STAMP)
	@tmp=$$(mktemp -d) && trap 'rm -rf "$$tmp"' EXIT && \
	$(BIN)/python -m backend.openapi "$$tmp/openapi.json" && \
	(cd frontend && node tools/api-typegen/gen.mjs "$$tmp/openapi.json" "$$tmp/api-types.ts") && \
	{ diff -u frontend/openapi.json "$$tmp/openapi.json" | head -40; \
	  diff -q frontend/openapi.json "$$tmp/openapi.json" >/dev/null && \
	  diff -q frontend/src/api-types.ts "$$tmp/api-types.ts" >/dev/null; } || \
	{ echo "frontend/openapi.json or frontend/src/api-types.ts is not what the API makes now:" \
	       "run 'make api-types' and commit both" >&2; exit 1; }

# ruff and mypy read their settings from pyproject.toml.
lint: $(PY_STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

# The docs site (mkdocs.yml): strict, so a broken link or a page missing from the nav fails.
docs: $(PY_STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

# The checks run two at a time (mypy alone takes 40 s of one core), then the tests.
checks: setup
	$(MAKE) --no-print-directory -j2 --output-sync=target checks-py test-fe

# The checks that need the venv.
checks-py: setup
	$(MAKE) --no-print-directory -j2 --output-sync=target lint api-types-check docs

# make test: the set-up's three parts at once (pip, npm, apt) with Vitest (it needs only npm's
# part, and pip's ~60 s on one core leave the other idle), then the other checks beside pytest:
# pytest leaves about 15% of the two cores idle (its tests wait on servers, workers and
# browsers) and the checks' ~50 CPU-seconds fill it. pytest prints as it runs; the checks'
# output comes when pytest ends. Either failing fails make test.
test:
	$(MAKE) --no-print-directory -j3 --output-sync=target setup system test-fe
	@log=$$(mktemp); trap 'rm -f "$$log"' EXIT; \
	$(MAKE) --no-print-directory checks-py >"$$log" 2>&1 & checks=$$!; \
	$(MAKE) --no-print-directory test-py; tests=$$?; \
	wait $$checks; checked=$$?; \
	echo "---- make checks ($$( [ $$checked -eq 0 ] && echo passed || echo FAILED)) ----"; \
	cat "$$log"; \
	[ $$tests -eq 0 ] && [ $$checked -eq 0 ]

# The hostile probe's settings for the API fuzz test (make test runs a smaller budget):
# 200 cases per operation and phase, 200 stateful scenarios per role. docs/api-limits.md
fuzz: $(PY_STAMP)
	FLATCELL_FUZZ_EXAMPLES=200 $(BIN)/pytest tests/backend/test_fuzz.py -rA -s

clean:
	rm -rf $(VENV) frontend/node_modules frontend/dist
