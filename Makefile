# Two entry points for a fresh clone: `make demo` (main job) and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: setup demo test test-slow lint clean

$(BIN)/icarus: pyproject.toml plugins/icarus-crazyflow/pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# The CPU build of torch first: a plain `torch` requirement would pull a multi-GB CUDA build.
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e ".[dev]"
	# The in-repo plugins (their own packages, found through the icarus.backends entry point).
	$(BIN)/pip install --quiet -e plugins/icarus-crazyflow
	touch $(BIN)/icarus

setup: $(BIN)/icarus

# The main job: train a PPO pilot on straight-3 with the default learner on MuJoCo, evaluate
# it, then fly the shipped pretrained pilot. 2 M steps: at 1 M, seed 0 of this recipe
# stayed short of the gates with both learners (docs/results.md, "A faster learner").
demo: setup
	rm -rf out/demo-run
	$(BIN)/icarus train --backend mujoco --track straight-3 --steps 2000000 --seed 0 --out out/demo-run --eval-episodes 20
	$(BIN)/icarus eval --policy out/demo-run --backend mujoco --track straight-3 --episodes 20 --seed 0 --json out/eval-demo-run.json
	$(BIN)/icarus eval --policy pretrained --backend mujoco --track straight-3 --episodes 100 --seed 0 --json out/eval-pretrained.json

# The default run (within 5 minutes on 2 cores); the tests marked slow (a sysid fit on
# crazyflow, sweeps across processes, the README's examples, ...) are the second step,
# which CI runs too.
test: setup
	$(BIN)/ruff check .
	$(BIN)/python -m pytest

test-slow: setup
	$(BIN)/python -m pytest -m slow

clean:
	rm -rf $(VENV) out runs *.egg-info
