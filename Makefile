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
	$(PY) -m pip install -q -e ".[dev,export,launchers]"
	touch $(STAMP)

# The main job: train OURS-LITE on Stage 1 of the Stage-5 map for 5 minutes, evaluate it on the
# Stage-1 game, and write a report. Each run starts afresh in $(OUT), so it is repeatable.
demo: $(STAMP)
	rm -rf $(OUT)
	OMP_NUM_THREADS=1 $(VENV)/bin/pursuit-train +experiment=demo hydra.run.dir=$(OUT)/train
	OMP_NUM_THREADS=1 $(VENV)/bin/pursuit-eval checkpoint=$(OUT)/train suite=main suite.stage=1 \
		episodes=100 seeds=[0] threads=1 hydra.run.dir=$(OUT)/eval
	OMP_NUM_THREADS=1 $(VENV)/bin/pursuit-report $(OUT)/eval --out $(OUT)/report --episode-steps 600
	$(VENV)/bin/pursuit-map preview stage5 --out $(OUT)/report/stage5.png
	@echo "demo: training log in $(OUT)/train, report in $(OUT)/report/report.md"

lint: $(STAMP)
	$(VENV)/bin/ruff check pursuit tests benchmarks launch

test: $(STAMP) lint
	$(PY) -m pytest -q

clean:
	rm -rf outputs multirun wandb .pytest_cache
