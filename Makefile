# The two commands of the README:
#   make demo   set everything up (.venv) and run the main job (the MPC expert crosses the trench: MP4, side view, metrics)
#   make test   set everything up (.venv) and run the whole test suite
PYTHON ?= python3
VENV   ?= .venv
TORCH  ?= torch==2.13.0
export MUJOCO_GL ?= egl

STAMP := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet "$(TORCH)"
	$(VENV)/bin/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/python scripts/run_expert.py --task trench --video --out runs/demo

# two workers: the suite is mostly single-threaded simulation and planning (plans are shared
# through the on-disk cache); TEST_WORKERS=0 runs it in one process
TEST_WORKERS ?= 2

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q -n $(TEST_WORKERS)

bench: $(STAMP)
	$(VENV)/bin/python scripts/bench_env.py
	$(VENV)/bin/python scripts/bench_expert.py

clean:
	rm -rf $(VENV) runs
