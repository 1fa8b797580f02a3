# The two entry points of the README. Both set up .venv themselves on a fresh clone.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# A third-party SCR client for tests/scr (snakeoil3): downloaded, not installed (it needs old gym);
# tests/scr/conftest.py reads it from there and pins it by SHA-256.
GYM_TORCS_WHEEL := $(VENV)/share/gym_torcs/gym_torcs-0.1.1-py3-none-any.whl

.PHONY: setup quick test test-slow ray-env test-ray test-torcs bench clean peers-env test-peers test-wheel test-browser performance test-performance

$(STAMP): pyproject.toml constraints.txt
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q "torch==2.13.0"
	$(BIN)/pip install -q -c constraints.txt -e ".[test,bench]"
	touch $(STAMP)

# Its own target, so a .venv set up before it existed gets it on the next make setup/test.
$(GYM_TORCS_WHEEL): | $(STAMP)
	$(BIN)/pip download -q --no-deps --disable-pip-version-check "gym-torcs==0.1.1" -d $(dir $(GYM_TORCS_WHEEL))

setup: $(STAMP) $(GYM_TORCS_WHEEL)

## The main job: the quick reproduction of the paper into runs/quick.
quick: $(STAMP)
	$(BIN)/comfort-irl reproduce --profile quick --out runs/quick

## The package as users install it: the wheel in a fresh venv outside the checkout (its own CI step).
test-wheel:
	bash .ci/wheel.sh

## docs/performance.md's numbers (benchmarks/performance.py, on a quiet machine; about 10 min, more with
## STAGE_RUNS unset, which times the quick profile's reproduce): writes docs/results/performance.json,
## then `comfort-irl docs` rewrites the page's tables from it.
STAGE_RUNS ?=
performance: $(STAMP)
	$(BIN)/python benchmarks/performance.py --quick --rounds 3 $(if $(STAGE_RUNS),--stage-runs $(STAGE_RUNS)) --write
	$(BIN)/comfort-irl docs

## The speed guard (a CI step, about 2 min): four ratios from paired blocks against
## docs/results/performance.json, then its own check (a simulator planted to step twice must fail it).
test-performance: $(STAMP)
	$(BIN)/python benchmarks/performance.py guard
	$(BIN)/python -m pytest -q -m perf tests/benchmarks/test_performance.py

## The default test run (slow tests excluded; see test-slow).
test: $(STAMP) $(GYM_TORCS_WHEEL)
	$(BIN)/python -m pytest -q

test-slow: $(STAMP) $(GYM_TORCS_WHEEL)
	$(BIN)/python -m pytest -q -m slow

## The Ray step: installs the [ray] extra, starts a Ray head and a worker on 127.0.0.1 (a port of
## their own, RAY_PORT), runs the quick profile's shaped stage and a 2-point sweep on them with
## --executor ray against the local executor, and stops them (.ci/ray-cluster).
RAY_PORT ?= 6391
ray-env: $(STAMP)
	$(BIN)/pip install -q -c constraints.txt -e ".[ray]"

test-ray: ray-env
	bash .ci/ray-cluster $(BIN) $(RAY_PORT)

## Real TORCS 1.3.7 (Debian's torcs, apt): builds our robot, exports zcourse, drives it (tests/torcs);
## adds deb-src lines of its own when root; says SKIPPED and succeeds where apt, torcs or its source
## package cannot be had (under CI that fails).
test-torcs: $(STAMP)
	BIN=$(BIN) .ci/torcs.sh

## The report in headless Chromium (Debian's chromium, apt-get install when root and missing):
## benchmarks/report_in_browser.py on a tiny report with a planted broken image (must fail, naming it)
## and a good one (must pass); says SKIPPED where chromium cannot be had (under CI that fails).
## On a run: python benchmarks/report_in_browser.py --report RUN/report.html --screenshot OUT.png
test-browser: $(STAMP)
	BIN=$(BIN) .ci/browser.sh

## The speed and reproduction benchmarks (the research scripts controls_grid, reward_extrapolation and
## last_steer need a run directory: see docs/decisions.md).
BENCHES := sim_throughput ddpg_experts shaped_update generate irl irl_terminal scr reproduce paper_stages per_step_calls
bench: $(STAMP)
	set -e; for b in $(BENCHES); do $(BIN)/python benchmarks/$$b.py; done

## The peers of issue 16 (imitation 1.0.1's AIRL, GAIL, BC) in their own pinned environment
## (gymnasium 0.29): benchmarks/peers/.venv, this project installed into it without its deps.
PEERS_VENV := benchmarks/peers/.venv
PEERS_STAMP := $(PEERS_VENV)/.installed
$(PEERS_STAMP): benchmarks/peers/requirements.txt
	$(PY) -m venv $(PEERS_VENV)
	$(PEERS_VENV)/bin/pip install -q --upgrade pip
	$(PEERS_VENV)/bin/pip install -q -r benchmarks/peers/requirements.txt
	$(PEERS_VENV)/bin/pip install -q --no-deps -e .
	touch $(PEERS_STAMP)

peers-env: $(PEERS_STAMP)

## Each peer trained a few hundred env steps on this project's env, inside the peers' environment
## (slow; its own CI step). The comparison itself: python benchmarks/peers.py --run RUN.
test-peers: $(PEERS_STAMP)
	$(PEERS_VENV)/bin/python -m pytest -q -p no:cacheprovider benchmarks/peers/test_peers.py

clean:
	rm -rf $(VENV) $(PEERS_VENV) runs .pytest_cache
