# Two commands set up a fresh machine: `make dataset` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
STORE ?= ./data/store
DEMO ?= ./data/demo_clip
export PREFECT_SERVER_ANALYTICS_ENABLED := false

.PHONY: install dataset test test-slow benchmarks serve clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip >/dev/null
	$(BIN)/pip install -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

dataset: $(STAMP)
	$(BIN)/ghost synth $(DEMO) --frames 240 --size 640x360
	$(BIN)/ghost label $(DEMO)/video.mp4 --store $(STORE) --size native
	@echo "store: $(STORE)  (inspect: $(BIN)/ghost store info --store $(STORE); export: $(BIN)/ghost export --store $(STORE) --out ./data/export)"

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

benchmarks: $(STAMP)
	$(BIN)/python benchmarks/label_accuracy.py

clean:
	rm -rf data/store data/demo_clip data/export
