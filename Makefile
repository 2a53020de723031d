# Two entry points for a fresh clone: `make demo` (setup + the main job) and `make test`
# (setup + lint + tests). Both are idempotent: setup reruns only when pyproject.toml changes.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= outputs/demo

.PHONY: setup demo test lint bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# torch first and by exact version, so pip takes the CPU build on disk and never a CUDA one.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	mkdir -p $(OUT)
	$(VENV)/bin/pursuit-map preview stage5 --out $(OUT)/stage5.png
	@echo "demo artefacts in $(OUT)/"

lint: $(STAMP)
	$(VENV)/bin/ruff check pursuit tests benchmarks

test: $(STAMP) lint
	$(PY) -m pytest -q

clean:
	rm -rf outputs multirun wandb .pytest_cache
