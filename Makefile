# The README's two commands: `make run` and `make test`. Everything they need is installed here.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PG_URL := postgresql+psycopg://postgres@127.0.0.1:55432/postgres
REDIS_URL := redis://127.0.0.1:56379/0
HOST ?= 127.0.0.1
PORT ?= 8000

.PHONY: run test venv lint services-start services-stop migrate clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check --upgrade pip
	$(PY) -m pip install -q --disable-pip-version-check -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP)

## make run: API + one worker on the embedded defaults (SQLite, SQLite broker), with demo data.
run: venv
	@scripts/system-deps.sh run
	$(VENV)/bin/dexprefs up --host $(HOST) --port $(PORT) --demo

## make test: installs PostgreSQL, Redis and Chromium if missing, starts them on loopback, then
## runs the whole suite on SQLite and the database tests again on PostgreSQL with Redis.
test: venv
	@scripts/system-deps.sh test
	@scripts/test-services.sh start
	$(PY) -m pytest -q --durations=15
	DEXPREFS_TEST_DATABASE_URL=$(PG_URL) DEXPREFS_TEST_BROKER_URL=$(REDIS_URL) $(PY) -m pytest -q -m db --durations=15

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check server worker sim dexprefs tests bench
	$(VENV)/bin/mypy

services-start:
	@scripts/test-services.sh start

services-stop:
	@scripts/test-services.sh stop

migrate: venv
	$(VENV)/bin/dexprefs migrate

clean:
	rm -rf var tests/artifacts
