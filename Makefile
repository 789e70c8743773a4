# lfo-lab: every figure and table by one command. `make help` lists targets.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
SCALE  ?= quick
# Each scale writes its own folders (quick: results/, smoke: results/smoke/, paper:
# results/paper/), so a tour does not stand in the way of a quick run: a run refuses an --out
# made with another config.
OUT    := results$(if $(filter quick,$(SCALE)),,/$(SCALE))
DEMOS  := --set demos_dir=$(OUT)/maze-demos
# At smoke scale a unit lasts seconds and starting a worker process (each imports the whole
# stack) costs more than it saves: each command runs in its own process. `figures` runs its two
# chains of commands at once (JOBS=1: one after the other), so that one chain's last units do
# not leave cores idle; paper scale runs them one after the other.
ifeq ($(SCALE),smoke)
RUN    := --workers 1
else
RUN    :=
endif
JOBS   ?= $(if $(filter paper,$(SCALE)),1,2)
# Inside `figures` the teacher database is made once, first (NODEMOS=1 below).
DEMOS_DEP := $(if $(NODEMOS),,demos)
# PIN=1 (default) installs the versions in requirements.lock; PIN=0 whatever pyproject.toml allows.
PIN    ?= 1
ifeq ($(PIN),1)
CONSTRAINTS := -c requirements.lock
endif

.DEFAULT_GOAL := help
.PHONY: help venv lock test test-all lint bench figures figures-maze figures-side figures-paper demos fig7 fig9 fig10 observe heldout lagr-train table1 lagr-eval table2 table3 table4 report tour reference clean

help: ## list targets
	@grep -E '^[a-zA-Z0-9_-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-15s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]' $(CONSTRAINTS)
	touch $(STAMP)

venv: $(STAMP) ## create .venv and install the project with dev tools (PIN=0: unpinned)

lock: $(STAMP) ## rewrite requirements.lock from the installed versions
	{ sed -n '1,2p' requirements.lock; $(BIN)/pip freeze --exclude-editable; } > requirements.lock.tmp
	mv requirements.lock.tmp requirements.lock

test: $(STAMP) ## run the test suite (the README's test command), without the slow tests
	$(BIN)/pytest

test-all: $(STAMP) ## the test suite with the slow tests (redundant with cheaper ones)
	$(BIN)/pytest -m "slow or not slow"

lint: $(STAMP) ## ruff
	$(BIN)/ruff check .

bench: $(STAMP) ## speed measurements (against bare pymunk and the LWPR reference, printed)
	$(BIN)/python -m bench
	$(BIN)/python -m bench.env
	$(BIN)/python -m bench.lwpr
	$(BIN)/python -m bench.direct_q
	$(BIN)/python -m bench.practice
	$(BIN)/python -m bench.lagr

demos: $(STAMP) ## teacher game database for the default board -> results/maze-demos/
	$(BIN)/maze demos --scale $(SCALE) $(RUN) --out $(OUT)/maze-demos

fig7: $(DEMOS_DEP) ## Fig 7: LfO then practice (tables, LWPR), Fig 10's primitive curves -> results/maze-practice/
	$(BIN)/maze practice --scale $(SCALE) $(RUN) $(DEMOS) --out $(OUT)/maze-practice

fig9: $(DEMOS_DEP) ## Fig 9: the distance weights swept one at a time -> results/maze-sweep/
	$(BIN)/maze sweep --scale $(SCALE) $(RUN) $(DEMOS) --out $(OUT)/maze-sweep

fig10: $(DEMOS_DEP) ## Fig 10: DIRECT Q-learning baseline (+ curves from fig7 when present) -> results/maze-direct-q/
	$(BIN)/maze direct-q --scale $(SCALE) $(RUN) $(DEMOS) \
	  --set practice_curves=$(OUT)/maze-practice/curves.csv --out $(OUT)/maze-direct-q

observe: $(DEMOS_DEP) ## Figs 3, 5, 7 (LfO): segmentation, wall-rolling error, LfO -> results/maze-observe/
	$(BIN)/maze observe --scale $(SCALE) $(RUN) $(DEMOS) --out $(OUT)/maze-observe

HELDOUT := zigzag open walls
# The held-out runs: the labyrinth's settings, 3 observed games, the paper's learner and the
# best variant only (chosen on the labyrinth), no Fig 10 curves (those are the labyrinth's);
# 5 test games (the scale's own at smoke), 3 practice trials per method at quick scale.
HELDOUT_VARIANTS ?= servo_dagger
HELDOUT_COMMON := --set 'n_observed=[3]' --set 'variants=[$(HELDOUT_VARIANTS)]' \
  $(if $(filter smoke,$(SCALE)),,--set n_test_games=5)
HELDOUT_PRACTICE := --set curves.n_trials=0 $(if $(filter quick,$(SCALE)),--set n_trials=3)
heldout: $(addprefix heldout-,$(HELDOUT)) ## LfO and practice (3 observed games) on the held-out boards -> results/maze-{demos,observe,practice}-heldout-*/

heldout-%: $(STAMP)
	$(BIN)/maze demos --scale $(SCALE) $(RUN) --set board=configs/mazes/heldout-$*.yaml \
	  --out $(OUT)/maze-demos-heldout-$*
	$(BIN)/maze observe --scale $(SCALE) $(RUN) --set board=configs/mazes/heldout-$*.yaml \
	  --set demos_dir=$(OUT)/maze-demos-heldout-$* $(HELDOUT_COMMON) \
	  --out $(OUT)/maze-observe-heldout-$*
	$(BIN)/maze practice --scale $(SCALE) $(RUN) --set board=configs/mazes/heldout-$*.yaml \
	  --set demos_dir=$(OUT)/maze-demos-heldout-$* $(HELDOUT_COMMON) $(HELDOUT_PRACTICE) \
	  --out $(OUT)/maze-practice-heldout-$*

lagr-train: $(STAMP) ## LAGR: train all five behaviours, models + Table I, Fig 11 -> results/lagr-train/
	$(BIN)/lagr train --behaviour all --scale $(SCALE) $(RUN) --out $(OUT)/lagr-train

table1: lagr-train ## LAGR Table I (results/lagr-train/table1.csv, table1.md)

lagr-eval: lagr-train ## LAGR: obstacle fields learned vs hand-coded, fixes, scorecards -> results/lagr-eval/
	$(BIN)/lagr eval --scale $(SCALE) $(RUN) --models $(OUT)/lagr-train --out $(OUT)/lagr-eval

table2: lagr-eval ## LAGR Table II: collision-free runs, collisions per run (results/lagr-eval/table2.*)

table3: lagr-eval ## LAGR Table III: mean times, all runs (results/lagr-eval/table3.*)

table4: lagr-eval ## LAGR Table IV: mean times, collision-free runs (results/lagr-eval/table4.*)

figures: $(STAMP) ## regenerate every figure and table at quick scale into results/ (+ REPORT.md)
	$(MAKE) demos SCALE=$(SCALE)
	$(MAKE) -j$(JOBS) figures-maze figures-side SCALE=$(SCALE) NODEMOS=1
	$(MAKE) fig10 SCALE=$(SCALE) NODEMOS=1
	$(MAKE) report SCALE=$(SCALE)

# The two chains `figures` runs (at once but at paper scale), about equally long (the held-out
# boards split between them). Fig 10 may run before Fig 7 has written the curves it draws, so
# `figures` runs it again at the end (its units are done by then: it only redraws). In the side
# chain LAGR and DIRECT come first, so that the held-out board and the sweep find the learner's
# kernels compiled by the maze chain's observe rather than compiling them a second time.
figures-maze:
	$(MAKE) observe SCALE=$(SCALE)
	$(MAKE) fig7 SCALE=$(SCALE)
	$(MAKE) heldout-open SCALE=$(SCALE)

figures-side:
	$(MAKE) lagr-eval SCALE=$(SCALE)
	$(MAKE) fig10 SCALE=$(SCALE)
	$(MAKE) heldout-zigzag SCALE=$(SCALE)
	$(MAKE) fig9 SCALE=$(SCALE)

report: $(STAMP) ## gather every report.md of the scale's folders into their REPORT.md
	$(BIN)/python -m experiments.report $(OUT)

tour: ## every figure and table end to end at smoke scale (a few minutes) into results/smoke/
	$(MAKE) figures SCALE=smoke

# REF_SCALE=smoke makes it from the tour instead (minutes rather than the quick run's).
REF_SCALE ?= quick
REF_OUT   := results$(if $(filter quick,$(REF_SCALE)),,/$(REF_SCALE))
reference: ## regenerate results/reference/ (quick scale) and the docs' generated status tables
	$(MAKE) figures SCALE=$(REF_SCALE)
	$(BIN)/python -m experiments.report $(REF_OUT) --reference results/reference

figures-paper: ## regenerate every figure and table at paper scale
	$(MAKE) figures SCALE=paper

clean: ## remove the venv and caches (results stay)
	rm -rf $(VENV) .pytest_cache .ruff_cache .numba_cache *.egg-info
