# Two entry points for a fresh clone: `make demo` (setup + the main job) and `make test`
# (setup + lint + tests). Both are idempotent: setup reruns only when pyproject.toml changes.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= outputs/demo

.PHONY: setup demo report test lint bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# torch first and by exact version, so pip takes the CPU build on disk and never a CUDA one.
	$(PY) -m pip install -q torch==2.13.0
	# editable_mode=compat: the clone's folder on sys.path, so that Hydra's plugin scan (pkgutil over
	# the hydra_plugins namespace) finds hydra_plugins/pursuit_sweeper; the default editable finder
	# imports it but cannot list it.
	$(PY) -m pip install -q -e ".[dev,export,launchers,sweep,pettingzoo,examples]" --config-settings editable_mode=compat
	touch $(STAMP)

# The main job, ~9 minutes on one core (9.5 measured 2026-12-17, with the setup check): (1) train
# OURS-LITE from scratch on Stage 1 of the Stage-5 map for 3 minutes and evaluate it there; (2) evaluate the shipped Stage-5 OURS-LITE checkpoint
# (models/ours_lite_s0, docs/results.md), GUIDANCE and APF+PN on the same 100 Stage-5 episodes, with
# a report whose first lines say in words whether each beat GUIDANCE (paired on those episodes);
# (3) render one Stage-5 episode of OURS-LITE and of APF+PN. Each run starts afresh in $(OUT), so it is repeatable.
SHIPPED ?= models/ours_lite_s0
demo: $(STAMP)
	rm -rf $(OUT)
	OMP_NUM_THREADS=1 $(VENV)/bin/pursuit-train +experiment=demo hydra.run.dir=$(OUT)/train
	OMP_NUM_THREADS=1 $(VENV)/bin/pursuit-eval checkpoint=$(OUT)/train suite=main suite.stage=1 \
		episodes=100 seeds=[0] method=ours_lite_3min tracker.backend=csv hydra.run.dir=$(OUT)/eval_train
	OMP_NUM_THREADS=1 $(VENV)/bin/pursuit-eval checkpoint=$(SHIPPED) suite=main episodes=100 seeds=[0] \
		tracker.backend=csv hydra.run.dir=$(OUT)/eval/shipped
	OMP_NUM_THREADS=1 $(VENV)/bin/pursuit-eval baseline=guidance suite=main episodes=100 seeds=[0] \
		tracker.backend=csv hydra.run.dir=$(OUT)/eval/guidance
	OMP_NUM_THREADS=1 $(VENV)/bin/pursuit-eval baseline=apf_pn suite=main episodes=100 seeds=[0] \
		tracker.backend=csv hydra.run.dir=$(OUT)/eval/apf_pn
	OMP_NUM_THREADS=1 $(VENV)/bin/pursuit-report $(OUT)/eval_train --out $(OUT)/report_train --episode-steps 600
	OMP_NUM_THREADS=1 $(VENV)/bin/pursuit-report $(OUT)/eval --out $(OUT)/report --no-episodes \
		> $(OUT)/verdicts.txt
	OMP_NUM_THREADS=1 $(VENV)/bin/pursuit-render checkpoint=$(SHIPPED) map=stage5 seed=0 video=[gif] \
		out=$(OUT)/render/ours_lite
	OMP_NUM_THREADS=1 $(VENV)/bin/pursuit-render baseline=apf_pn map=stage5 seed=0 video=[gif] \
		out=$(OUT)/render/apf_pn
	$(VENV)/bin/pursuit-map preview stage5 --out $(OUT)/report/stage5.png
	@echo "demo: training log in $(OUT)/train; reports in $(OUT)/report_train/report.md (3-minute run, Stage 1)"
	@echo "      and $(OUT)/report/report.md (shipped OURS-LITE, GUIDANCE and APF+PN, Stage 5); episodes in $(OUT)/render"
	@echo "demo: who won on the same 100 Stage-5 episodes (paired against GUIDANCE, 95 % CI):"
	@grep '^main/nominal: ' $(OUT)/verdicts.txt | sed 's/^main\/nominal: /      /'

# The report of record (docs/results.md), rebuilt from what the repository holds: the archived
# episode tables (results/eval) and the training logs shipped beside the checkpoints (models/).
RECORD ?= outputs/record
report: $(STAMP)
	OMP_NUM_THREADS=1 $(VENV)/bin/pursuit-report results/eval --curves models --ci hierarchical \
		--no-episodes --out $(RECORD)

lint: $(STAMP)
	$(VENV)/bin/ruff check pursuit tests benchmarks launch hydra_plugins examples

# Two pytest workers, one per core, each test file on one worker (its module fixtures built once):
# the suite is mostly single-threaded processes, so the second core halves its wall time.
test: $(STAMP) lint
	$(PY) -m pytest -q -n 2 --dist loadfile

clean:
	rm -rf outputs multirun wandb .pytest_cache
