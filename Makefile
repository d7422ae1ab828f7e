# Two entry points of the README: `make demo` (main job on its defaults) and `make test`.
# Each sets up the virtual environment on first use.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-fast mutation lint bench results reference lock clean

setup: $(STAMP)

# The numerics contract: every package at the version requirements.lock pins (torch's CPU build
# from this machine's disk: an unpinned torch could pull a CUDA build), the project without
# resolving anything more.
$(STAMP): pyproject.toml requirements.lock
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet pip==26.3.1
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps -e .
	touch $(STAMP)

# Re-resolve the dependencies of pyproject.toml in a scratch venv and write requirements.lock.
lock:
	rm -rf .venv-lock && $(PYTHON) -m venv .venv-lock
	.venv-lock/bin/pip install --quiet pip==26.3.1 torch==2.13.0 && .venv-lock/bin/pip install --quiet '.[dev]'
	(sed -n 1,2p requirements.lock; .venv-lock/bin/pip freeze --exclude-editable | grep -v '^icp.pipeline' | sort -f) > requirements.lock.new
	mv requirements.lock.new requirements.lock && rm -rf .venv-lock

demo: $(STAMP)
	$(PY) -m icp_pipeline

# Two pytest-xdist workers (tests that share a module fixture on one of them: tests/conftest.py);
# PYTEST_WORKERS=0 runs in one process, PYTEST_ARGS adds options (e.g. --basetemp=/tmp/pt).
PYTEST_WORKERS ?= 2
PYTEST = $(PY) -m pytest -n $(PYTEST_WORKERS) --dist loadscope $(PYTEST_ARGS)

test: $(STAMP)
	$(PYTEST) tests

test-fast: $(STAMP)
	$(PYTEST) tests -m "not slow"

# Mutation testing (docs/testing.md), not part of CI: mutmut on the bookkeeping modules, a group
# of modules at a time in scratch copies under runs/mutation, then the hand mutations of the numba
# kernels; writes runs/mutation/report.md. A full run takes hours (not measured yet);
# MUTATION_ARGS narrows it, e.g. MUTATION_ARGS="conformal --files icp_pipeline/conformal/quantile.py".
MUTATION_ARGS ?=
mutation: $(STAMP)
	$(PY) mutation/run.py $(MUTATION_ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check . && $(VENV)/bin/ruff format --check .

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

# Every generated file of docs/results rebuilt from scratch (fresh runs under RESULTS_RUNS),
# then stamped with the commit and the seeds (docs/results/PROVENANCE.md). README.md is
# hand-written and kept; beyond.md is rebuilt by analysis/beyond.py from the runs its header
# names (its tuning runs are exploratory). About 13 min on a quiet 2-core machine before the
# fallback study and the claims' dense regime (issue 26) joined it: add about 20 min.
RESULTS_RUNS ?= runs/results
WINDOWS = record=none launcher=joblib cases=100 predictor=transformer,cv simulator=orca,social_force \
	hydra.sweep.dir=$(RESULTS_RUNS)/windows
# The episode figure (docs/results/table1/episode.png): ICP and OffCP (Table 1 rows icp1,
# offcp_pse) recorded with record=mcap on one case of the Table 1 runs, the one with the largest
# paired ICP - OffCP difference in CR among the cases both completed (analysis/episode_case.py);
# shard.count = cases and shard.index = that case run it alone, with the same scenario.
EPISODE = table_row=icp1,offcp_pse humans=10 cases=100 shard.count=100 record=mcap progress=false \
	name=episode hydra.sweep.dir=$(RESULTS_RUNS)/episode
# The claims study's dense regime (issue 26): the 10-human rows at 20 humans, transformer / orca.
CLAIMS_DENSE = predictor=transformer simulator=orca humans=20 \
	claim_row=icp,icp_blind,icp_blind_masked,offcp,offcp_masked,acp_a,acp_w,nominal,icp_cs2,icp_ni1,icp_ni10,icp_cs64,orca
results: $(STAMP)
	rm -rf $(RESULTS_RUNS) docs/results/table1 docs/results/density docs/results/claims docs/results/fallback docs/results/windows.* docs/results/PROVENANCE.md
	nice $(PY) -m icp_pipeline -m experiment=table1 hydra.sweep.dir=$(RESULTS_RUNS)/table1
	nice $(PY) -m icp_pipeline -m $(EPISODE) shard.index=$$($(PY) -m icp_pipeline.analysis.episode_case $(RESULTS_RUNS)/table1)
	nice $(PY) -m icp_pipeline -m experiment=density hydra.sweep.dir=$(RESULTS_RUNS)/density
	nice $(PY) -m icp_pipeline -m experiment=claims hydra.sweep.dir=$(RESULTS_RUNS)/claims
	nice $(PY) -m icp_pipeline -m experiment=claims $(CLAIMS_DENSE) hydra.sweep.dir=$(RESULTS_RUNS)/claims_dense
	nice $(PY) -m icp_pipeline -m experiment=fallback hydra.sweep.dir=$(RESULTS_RUNS)/fallback
	nice $(PY) -m icp_pipeline -m $(WINDOWS) seed=1 method=icp method.windows=simulated,matched,anchored,both
	nice $(PY) -m icp_pipeline -m $(WINDOWS) seed=0 method=icp method.windows=simulated,matched
	nice $(PY) -m icp_pipeline -m $(WINDOWS) seed=1 method=offcp method.windows=simulated,matched,both
	$(PY) -m icp_pipeline.analysis $(RESULTS_RUNS)/table1 --out docs/results/table1 --only table1,per_case,runtime,coverage
	$(PY) -m icp_pipeline.record.episode_figure $(RESULTS_RUNS)/episode/icp_*/logs/*.mcap $(RESULTS_RUNS)/episode/offcp_*/logs/*.mcap \
		--out docs/results/table1/episode.png --note "$$($(PY) -m icp_pipeline.analysis.episode_case $(RESULTS_RUNS)/table1 --print note)"
	$(PY) -m icp_pipeline.analysis $(RESULTS_RUNS)/density --out docs/results/density --only table1,density,runtime,coverage
	$(PY) -m icp_pipeline.analysis $(RESULTS_RUNS)/claims $(RESULTS_RUNS)/claims_dense --out docs/results/claims --only claims
	$(PY) -m icp_pipeline.analysis $(RESULTS_RUNS)/fallback --out docs/results/fallback --only fallback
	$(PY) -m icp_pipeline.analysis $(RESULTS_RUNS)/windows --out docs/results --only windows
	rm -f docs/results/*.ipynb docs/results/*/*.ipynb
	$(PY) -m icp_pipeline.analysis.stamp docs/results --runs $(RESULTS_RUNS)

# The job folders the test suite audits bit for bit (tests/integration/test_reference_runs.py):
# regenerate them, and say so in the commit, only when a change of results is intended.
REFERENCE = tests/reference_runs
reference: $(STAMP)
	rm -rf $(REFERENCE)
	$(PY) -m icp_pipeline -m method=icp predictor=transformer humans=6 cases=2 record=mcap \
		progress=false name=reference hydra.sweep.dir=$(REFERENCE)
	$(PY) -m icp_pipeline -m method=offcp,aicp predictor=transformer humans=6 cases=1 \
		record=none progress=false name=reference hydra.sweep.dir=$(REFERENCE)
	rm -rf $(REFERENCE)/multirun.yaml $(REFERENCE)/*/.locks $(REFERENCE)/*/icp_pipeline.log

clean:
	rm -rf $(VENV) build *.egg-info icp_pipeline/__pycache__/numba-*
