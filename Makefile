# One-command setup, test and demo. Every target starts from `setup`, which
# creates or refreshes .venv with the machine's python3; a second run is a no-op.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
PKGS   := vsj_msgs_py vsj_sim_ros vsj_ppc_ros vsj_studies vsj_bringup
PKG_META := $(foreach p,$(PKGS),$(p)/setup.py $(p)/setup.cfg $(p)/package.xml)
# --use-pep517: a PEP 660 editable install puts console scripts in .venv/bin (the legacy
# `setup.py develop` would honour setup.cfg and put them in lib/<pkg>, which is for colcon).

# Localhost-only discovery for every process started from here.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: setup test test-portable soak demo demo-1khz demo-arm bench clean

setup: $(STAMP)

$(STAMP): requirements.txt $(PKG_META) Makefile
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check -r requirements.txt
	$(BIN)/python -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation --use-pep517 \
		$(foreach p,$(PKGS),-e ./$(p))
	@touch $(STAMP)
	@echo "setup: $(VENV) ready ($$($(BIN)/python --version))"

# The soak runs 40 simulated seconds here (under a minute wall on a 2-core VM); `make soak` runs 10 minutes.
test: setup
	VSJ_SOAK_SECONDS=$${VSJ_SOAK_SECONDS:-40} $(BIN)/python -m pytest -q --durations=15 tests

# The suite twice: numpy's SIMD dispatch as this CPU allows, then narrowed to the x86-64-v2
# baseline (no AVX2/FMA3/AVX-512 kernels: other last bits of exp, log, sums), as another
# x86-64 machine would run it. Each run prints the dispatch it used.
NPY_NARROW := X86_V3 X86_V4 AVX512_ICL AVX512_SPR
SIMD_REPORT := $(BIN)/python -c "from numpy._core._multiarray_umath import __cpu_dispatch__ as d, __cpu_features__ as f; print('numpy SIMD dispatch:', [x for x in d if f[x]] or 'baseline only')"
test-portable: setup
	@$(SIMD_REPORT)
	$(MAKE) --no-print-directory test
	@NPY_DISABLE_CPU_FEATURES="$(NPY_NARROW)" $(SIMD_REPORT)
	NPY_DISABLE_CPU_FEATURES="$(NPY_NARROW)" $(MAKE) --no-print-directory test

soak: setup
	VSJ_SOAK_SECONDS=600 $(BIN)/python -m pytest -q -s tests/test_soak.py

# Section IV: the paper's gains at 10 kHz with the 24 V supply for 10 s; prints the metrics
# and the run beside the paper's claims for Figs. 5-7 (measured | paper | holds).
demo: setup
	$(BIN)/vsj-demo --config config/scenario_paper.yaml --out runs/paper --overwrite

# The paper's scenario at 1 kHz with the 24 V supply, lockstep, and the exact-sampling gains
# (config/ppc_1khz_exact.yaml).
demo-1khz: setup
	$(BIN)/vsj-demo --config config/scenario_1khz.yaml --rate 1000 --out runs/paper_1khz --overwrite

# The two-joint arm (issue 24): vsj-sim config/arm_2dof.yaml + vsj-ppc config/ppc_arm_2dof.yaml
# on the arm reference, lockstep, 1 kHz, 24 V, 10 s; metrics per joint, figures *_joint<i>.png.
demo-arm: setup
	$(BIN)/vsj-demo --config config/scenario_arm.yaml --out runs/arm --overwrite

# Loop performance, then 3 ten-minute real-time runs of each layout (two processes, composed)
# at 1 kHz with the delay-tolerant gains under SCHED_FIFO 50 (where allowed; the bench says
# when not): about 70 minutes. `vsj-bench --quick` takes one.
bench: setup
	$(BIN)/vsj-bench --runs 3 --realtime-seconds 600 --rt-priority 50 --save-dir runs/bench_rt \
		--ppc-params config/ppc_1khz.yaml --out runs/bench.json

clean:
	rm -rf $(VENV) build install log runs .pytest_cache
