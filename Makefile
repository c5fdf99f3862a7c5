# The two commands of the README: `make demo` (the main job) and `make test` (the suite).
# `make deploy-test`: the compose deployment built and run in Docker (docs/DEPLOY.md; needs a
# running Docker engine and docker-compose; not part of `make test`).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test lint bench clean deploy-test

$(BIN)/autolabel: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first and pinned: the CPU build from local disk, never a CUDA download
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[dev]'
	touch $@

demo: $(BIN)/autolabel
	$(BIN)/autolabel demo

test: $(BIN)/autolabel
	$(BIN)/python -m pytest -q

deploy-test: $(BIN)/autolabel
	$(BIN)/python tests/deploy/stack.py $(DEPLOY_TEST_ARGS)

lint: $(BIN)/autolabel
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/python tools/import_graph.py > /dev/null

clean:
	rm -rf $(VENV) .pytest_cache
