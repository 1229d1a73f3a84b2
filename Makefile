# kneectl: every target creates .venv when it is missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_WORKERS ?= 2

.PHONY: setup run test lint typecheck bench validate popovic study table safety-doc fault-sweep stress compat-numpy1 compat-typer bench-evaluate bench-memory osl-test install-test bench-dashboard mujoco-doc standing-doc turns-doc stairs-doc normative-band clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

## The main job on the built-in default: the simulated leg driven by the bundled real recording
## (PRM -> TG -> PID -> simulated knee, safety supervisor), plus the PRM's own outputs.
run: $(STAMP)
	$(BIN)/kneectl run --out out/run
	$(BIN)/kneectl recognize --out out/recognize

## Lint, type-check and run the test suite (TEST_WORKERS processes, a test file each at a time;
## TEST_WORKERS=0 runs it in this process).
test: $(STAMP)
	$(BIN)/ruff check src tests bench examples
	$(BIN)/mypy
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile

lint: $(STAMP)
	$(BIN)/ruff check src tests bench examples

typecheck: $(STAMP)
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python bench/bench_prm.py
	$(BIN)/python bench/bench_control.py
	$(BIN)/python bench/bench_tg.py
	$(BIN)/python bench/bench_runtime.py
	$(BIN)/python bench/bench_dashboard.py

## The stress variants of two gaitpdb walks in the closed loop (writes docs/stress.json/.md)
stress: $(STAMP)
	$(BIN)/python -m kneectl.reports.stress ../shared/data/physionet-gaitpdb

## The dashboard's cost to the loop and its screenshot (docs/dashboard.md, docs/dashboard.png)
bench-dashboard: $(STAMP)
	$(BIN)/python bench/bench_dashboard.py

## Peak memory of kneectl run --fast for 5 min and 1 h at 1 kHz (writes docs/bench_memory.json and its block in docs/runtime.md)
bench-memory: $(STAMP)
	$(BIN)/python bench/bench_memory.py

## kneectl evaluate on all of ../shared/data, serial vs 2 Dask workers (writes docs/evaluate.md)
bench-evaluate: $(STAMP)
	$(BIN)/python bench/bench_evaluate.py

## Rebuild the packaged default TG table from the CC BY 4.0 BMClab trials, extended to 84-126 steps/min by the speed model at the CC BY 4.0 WBDS cadences
table: $(STAMP)
	$(BIN)/kneectl table build --data ../shared/data --out src/kneectl/data/tg_default_table.json bmclab wbds
	$(BIN)/kneectl table thigh --data ../shared/data --out src/kneectl/data/thigh_template.json

## Rebuild the packaged normative knee-flexion band of report.html's gait-cycle figure from the CC BY 4.0 BMClab and MIT biomechZoo trials
normative-band: $(STAMP)
	$(BIN)/python -m kneectl.reports.normative_band --data ../shared/data --out src/kneectl/data/normative_knee_band.json

## Popović 1991 torque-limit study (out/torque-limits) and its report (docs/popovic1991.md)
study: $(STAMP)
	$(BIN)/kneectl study torque-limits --data ../shared/data --out out/torque-limits

popovic: $(STAMP)
	$(BIN)/kneectl study torque-limits --data ../shared/data --out out/torque-limits --doc docs/popovic1991.md

## docs/mujoco.md: kneectl, the OSL FSM and a locked knee on the MuJoCo OSL (30 s each)
mujoco-doc: $(STAMP)
	$(BIN)/python -m kneectl.reports.mujoco

## docs/standing.md: the PRM on the 12 BMClab PDS quiet-standing trials (issue 20, item 1)
standing-doc: $(STAMP)
	$(BIN)/python -m kneectl.reports.standing ../shared/data

## docs/stairs.md: stairs up from the thigh at the prosthetic strike (issue 20; reads docs/mujoco.json)
stairs-doc: $(STAMP)
	$(BIN)/python -m kneectl.reports.stairs ../shared/data

## docs/turns.md: the curve portion on the biomechZoo turning trials (issue 20, item 2)
turns-doc: $(STAMP)
	$(BIN)/python -m kneectl.reports.turns ../shared/data

## docs/safety.md from data/safety.toml (the hazard table the supervisor loads)
safety-doc: $(STAMP)
	$(BIN)/python -m kneectl.reports.safety docs/safety.md

## Every fault kind at 10 points x 3 strides of the bundled walk, and the 15 clean gaitpdb walks
## (false detections): docs/fault_sweep.json and its section of docs/safety.md (~15 min)
fault-sweep: $(STAMP)
	$(BIN)/python -m kneectl.reports.safety --sweep ../shared/data/physionet-gaitpdb

validate: $(STAMP)
	$(BIN)/kneectl validate --data ../shared/data --out docs/validation.md

## The suite on NumPy 1.26 (the oldest NumPy the core supports; pyarrow < 26 for it: 26 refuses NumPy 1.x)
compat-numpy1:
	test -x .venv-np1/bin/python || $(PY) -m venv .venv-np1
	.venv-np1/bin/python -m pip install -q "numpy==1.26.4" "pyarrow<26" -e '.[dev]'
	.venv-np1/bin/python -m pytest

## The OSL adapter in opensourceleg's offline mode (opensourceleg pins numpy < 2: own venv)
osl-test:
	test -x .venv-osl/bin/python || $(PY) -m venv .venv-osl
	.venv-osl/bin/python -m pip install -q "pyarrow<26" "opensourceleg[dephy]==3.5.0" smbus2 \
		-e '.[dev,lsl]'
	.venv-osl/bin/python -m pytest -q tests/test_hardware.py
## pip install kneectl as a new user meets it: a wheel of the tracked files into a fresh venv
## per target (the core only, or one extra), then that target's commands; prints the times.
## make install-test EXTRAS="core plots io analysis parallel lsl mujoco osl dashboard"
EXTRAS ?= core
install-test:
	PY=$(PY) bash .ci/install-test $(EXTRAS)

## The CLI tests on the oldest typer declared (0.25, which still depends on click)
compat-typer:
	test -x .venv-typer/bin/python || $(PY) -m venv .venv-typer
	.venv-typer/bin/python -m pip install -q "typer==0.25.0" "click==8.5.1" -e '.[dev]'
	.venv-typer/bin/python -m pytest tests/test_cli.py tests/test_cli_errors.py

clean:
	rm -rf $(VENV) .venv-osl out build src/*.egg-info
