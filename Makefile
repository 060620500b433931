# Two set-up-and-go targets (README): `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export DAGSTER_HOME := $(CURDIR)/dagster_home
export EGL_PLATFORM := surfaceless
export MLFLOW_DISABLE_TELEMETRY := true
export DO_NOT_TRACK := 1
# one BLAS/OpenMP thread per process (work is parallel over processes; see bench/grounding.py)
OPENBLAS_NUM_THREADS ?= 1
OMP_NUM_THREADS ?= 1
MKL_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS OMP_NUM_THREADS MKL_NUM_THREADS

.PHONY: demo test install clean-artifacts

$(STAMP): pyproject.toml
	@# the sandbox's seccomp filter needs the system's libseccomp (present on Debian; installed if missing)
	@ldconfig -p | grep -q libseccomp.so.2 || (apt-get update -qq && apt-get install -y -qq libseccomp2)
	@# the UI test drives Debian's chromium (Playwright never downloads a browser here)
	@test -x /usr/bin/chromium || (apt-get update -qq && apt-get install -y -qq --no-install-recommends chromium)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,hands]'
	@# the hands extra's model: the last MediaPipe wheels that carry their hand models (its pins are wrong)
	$(BIN)/python -m pip install --quiet --no-deps mediapipe==0.10.14
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/vlmimic demos --tasks put_block_on_plate,open_drawer --per-task 5 --env seen --seed 0 --out datasets/demos
	@# with one baseline and one adapter ablation beside the default, so the report shows those tables
	$(BIN)/vlmimic run --videos datasets/demos --variants default,code_as_policies,adapt_iterations_0
	$(BIN)/vlmimic report --out datasets/report

test: $(STAMP)
	$(BIN)/python -m pytest -q

clean-artifacts:
	rm -rf datasets/artifacts/* datasets/mlflow datasets/report dagster_home/storage dagster_home/*.db dagster_home/history dagster_home/schedules
