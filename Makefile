# S3D-OWNS — every target bootstraps .venv on a fresh machine (torch pinned ==2.13.0, the CPU wheel).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
PKGS := -e shared -e services/planner -e services/sim -e services/trainer

.PHONY: venv lock test demo serve bench lint clean gl-deps render coverage mutate calibration flywheel zenoh-certs

$(STAMP): requirements.lock shared/pyproject.toml services/planner/pyproject.toml services/sim/pyproject.toml services/trainer/pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q -r requirements.lock
	$(BIN)/python -m pip install -q --no-build-isolation $(PKGS)
	@touch $(STAMP)

venv: $(STAMP)

## make lock: recompile requirements.lock from requirements.in (exact pins of every package, direct and transitive).
## pip-compile sees this machine's CPU torch wheel as 2.13.0+cpu; the lock names the public 2.13.0, which it matches.
lock:
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q pip-tools==7.7.0
	$(BIN)/pip-compile -q --allow-unsafe --strip-extras --no-emit-index-url --no-emit-find-links \
		$(if $(UPGRADE),--upgrade) -o requirements.lock requirements.in
	sed -i 's/^torch==\([0-9.]*\)+cpu/torch==\1/' requirements.lock

## make test: the whole test suite (unit, contract over real HTTP, integration over real zenoh + MuJoCo), on
## TEST_WORKERS pytest-xdist processes (default 2, the cores of this machine; 0 runs it serially in one process).
## --dist loadfile keeps each file's tests, and so its module-scoped servers and stacks, in one worker.
TEST_WORKERS ?= 2
test: venv
	$(BIN)/python -m pytest -q $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadfile) tests

## make coverage: the whole suite under coverage (subprocesses included: `patch = subprocess` in .coveragerc);
## line coverage of the cores (planner core, executor, traversal, terrain) with a 90 % floor.
coverage: venv
	@rm -f .coverage .coverage.*
	S3D_COVERAGE_DIR=$(CURDIR) $(BIN)/python -m pytest -q -p no:cacheprovider --cov --cov-report=term-missing tests

## make mutate: mutmut 3 on the cores (planner core, traversal, executor, go1/state.py), one group of modules at a time
## against the tests that drive it (tools/mutate.py --list); MUTATE_GROUPS="search diagnose" runs some. Long: a report
## (build/mutate/report.md, every survivor's diff), not a CI step.
MUTATE_GROUPS ?=
mutate: venv
	nice -n 10 $(BIN)/python tools/mutate.py $(MUTATE_GROUPS)

## make demo: plan the built-in maps with S3D and the obstacle-avoidance baseline; table + PNGs in out/demo
demo: venv
	$(BIN)/python -m s3d_planner demo --out out/demo

## make serve: zenoh router of our own + planner on 127.0.0.1:8080 + sim, in the foreground (Ctrl-C stops all);
## the sim runs in real time (S3D_SIM_REALTIME=1 unless set) so that the live view at http://127.0.0.1:8080/ shows
## the robot walking at its own pace
S3D_SIM_REALTIME ?= 1
serve: venv
	S3D_SIM_REALTIME=$(S3D_SIM_REALTIME) $(BIN)/python -m s3d_shared.stack

## make zenoh-certs: docker/zenoh/certs/ for compose's zenoh over TLS (git-ignored): our CA, the router's certificate
## for zenoh, localhost and 127.0.0.1, and client certificates for mutual TLS; openssl only, no venv needed.
## Existing files are kept (clients trust that CA); FORCE=1 makes a new CA and everything it signs.
zenoh-certs:
	$(PY) shared/s3d_shared/certs.py --out docker/zenoh/certs $(if $(FORCE),--force)

## make bench: the benchmark tables (planner incl. OMPL reference, sim throughput, trainer env steps/s)
bench: venv
	$(BIN)/python bench/planner.py --quick
	$(BIN)/python bench/sim.py --quick
	$(BIN)/python bench/trainer_env.py --quick

## make calibration: refit the per-edge success calibration (models/predictors/calibration.md) and measure plan-level
## calibration on executed plans (bench/results/calibration.md, models/predictors/plan_calibration.json); CAL_ARGS
## sizes the plan run (default 10 families x 3 levels x 2 pairs x 4 course seeds x 3 planners + built-in maps, K = 10;
## ~4 min on 2 cores)
CAL_ARGS ?= --course-seeds 0 1 3 4 --pairs 2 --builtin --k 10 --workers 2
calibration: venv
	$(BIN)/python -m s3d_trainer calibrate
	$(BIN)/python bench/calibration.py $(CAL_ARGS) --fresh --write-plan-model

## make flywheel: plan-like cost data on course maps (generator seeds 2, 5 and 6, never the benchmark's 0, 1, 3 and 4),
## predictors on the union with the sim's logged executions in runs/edges (S3D_SIM_LOG_EDGES=runs/edges), then make
## calibration (~4 min collection, ~4 min predictors, ~4 min calibration on 2 cores); a new policy needs
## COLLECT_ARGS=--overwrite
flywheel: venv
	$(BIN)/python bench/courses/generate.py --out out/courses_collect --sizes 10 20 --seed 2 5 6 --pairs 1 --no-png
	$(BIN)/python -m s3d_trainer collect --world courses --courses-dir out/courses_collect --layouts 180 \
		--tasks-per-arena 12 --workers 2 $(COLLECT_ARGS)
	$(BIN)/python -m s3d_trainer predictors --datasets models/datasets/costs $$(test -d runs/edges && echo runs/edges) \
		--minutes 6
	$(MAKE) calibration

## make gl-deps: the Debian GL libraries headless rendering needs (EGL, OSMesa), installed only when missing
gl-deps:
	@if ldconfig -p | grep -q 'libEGL.so.1' && ldconfig -p | grep -q 'libOSMesa'; then echo "GL libraries present"; \
	else (apt-get update -qq && apt-get install -y -qq libegl1 libgl1-mesa-dri libosmesa6) || \
	echo "could not install GL libraries: rendering will be unavailable"; fi

## make render: execute the built-in min_energy plan in the sim with the committed policy; render it (PNG) and record it (.rrd)
render: venv gl-deps
	$(BIN)/python -m s3d_planner demo --out out/demo --samples 600 > /dev/null
	MUJOCO_GL=egl $(BIN)/python -m s3d_sim run --map min_energy --plan out/demo/min_energy.plan.json --trials 1 \
		--render out/demo/min_energy_sim.png --record out/demo/min_energy.rrd
	@echo "Rerun recording: out/demo/min_energy.rrd (open with: $(BIN)/rerun out/demo/min_energy.rrd)"

lint: venv
	$(BIN)/python -m ruff check shared services tests bench tools

clean:
	rm -rf out .pytest_cache
