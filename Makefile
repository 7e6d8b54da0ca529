# posebench: `make demo` and `make test` are the whole quick start; both bootstrap .venv.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# the demo needs only the scorer and the baselines: no torch, onnx or pytest
DEMO_STAMP := $(VENV)/.installed-demo

.PHONY: install install-demo lint test test-fast check-boards boards demo bench annotate-eval site reproduce reproduce-smoke reproduce-v1 pretrained reproduce-check clean

install: $(STAMP)

install-demo: $(DEMO_STAMP)

# setup.py builds the optional compiled kernels (metrics/_iou_c.c, metrics/_kernels_c.c) in place
$(DEMO_STAMP): pyproject.toml setup.py metrics/_iou_c.c metrics/_kernels_c.c
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -e .
	touch $(DEMO_STAMP)

# Everything (tests, RePoNet). torch is installed first, as the CPU build of TORCH_VERSION: the
# requirement names the build (torch==2.13.0+cpu), so pip cannot pick the multi-GB CUDA one.
# A local wheel (one pip finds without an index: --find-links, e.g. $PIP_FIND_LINKS) is used
# when there is one, its dependencies from the usual index; otherwise torch and its dependencies
# come from PyTorch's CPU wheel index, TORCH_INDEX (make install TORCH_INDEX=URL for a mirror).
TORCH_VERSION ?= 2.13.0
TORCH_INDEX   ?= https://download.pytorch.org/whl/cpu
TORCH_REQ     := torch==$(TORCH_VERSION)+cpu

$(STAMP): $(DEMO_STAMP)
	if $(PY) -m pip install --quiet --dry-run --no-index --no-deps "$(TORCH_REQ)" >/dev/null 2>&1; \
	then $(PY) -m pip install --quiet "$(TORCH_REQ)"; \
	else $(PY) -m pip install --quiet "$(TORCH_REQ)" --index-url "$(TORCH_INDEX)" || { echo \
	  "no local $(TORCH_REQ) wheel and none from $(TORCH_INDEX): give pip one or set TORCH_INDEX"; \
	  exit 1; }; fi
	$(PY) -m pip install --quiet -e ".[test,reponet]"
	touch $(STAMP)

# the linter first (rules in pyproject.toml, [tool.ruff]): a second, then the tests
lint: install
	$(PY) -m ruff check .

test: install lint check-boards
	$(PY) -m pytest -n 2 -q

# the baselines on a fixed synth split, regenerated through the CLI and checked against the
# committed boards in results/leaderboards/ (fails naming method and metric; README.md)
check-boards: install
	$(PY) -m posebench.testing.boards check

# re-record those boards after a deliberate change of a baseline's numbers (then commit them)
boards: install
	$(PY) -m posebench.testing.boards record

test-fast: install
	$(PY) -m pytest -n 2 -q -m "not slow"

demo: install-demo
	$(VENV)/bin/posebench demo

# benchmarks run as modules from the repository root (they import tests' slow references);
# every script runs, a script that misses its target exits 1, and the failing ones are listed
# at the end (exit 1 then); the figures of each are on its own output
bench: install
	@failed=""; for f in benchmarks/bench_*.py; do m=$$(basename $$f .py); echo "== $$m"; \
	  $(PY) -m benchmarks.$$m || failed="$$failed $$m"; done; \
	if [ -n "$$failed" ]; then echo "bench: missed a target or failed:$$failed"; exit 1; fi; \
	echo "bench: every script met its targets"

# the accuracy of posebench annotate on generated wild videos (docs/annotate.md; tens of
# minutes of CPU): keyframes every 10 / 25 / 50 frames, the three propagation modes, the stress videos
annotate-eval: install
	$(PY) -m benchmarks.bench_annotate --frames 100 --every 10 25 50 --modes track \
	  --work annotate-eval --json annotate-eval/results.json --stress
	$(PY) -m benchmarks.bench_annotate --frames 100 --every 50 --modes direct chain \
	  --work annotate-eval

# the static leaderboard website (docs/site.md) from results/leaderboards and the published
# comparison tables, into site/ (not committed); open site/index.html. The boards' score files
# are regenerated first (as check-boards does, into build/) so that method pages have curves.
site: install
	$(PY) -m posebench.testing.boards scores --work build/site-scores > /dev/null
	$(VENV)/bin/posebench site --published --scores build/site-scores/scores --out site --force

# Does unlabelled wild data help RePoNet? Paired fine-tunes from one pre-trained model (docs/reponet.md,
# "Paired reproduction"): resumable, every task cached under build/reproduction-paired/; each call
# starts no new task after MAX_MINUTES (exit 3: run it again to continue); results/reproduction-paired/
MAX_MINUTES ?= 110
reproduce: install
	$(PY) -m reponet.paired --budget full --jobs 2 --max-minutes $(MAX_MINUTES)

reproduce-smoke: install
	$(PY) -m reponet.paired --budget smoke --jobs 2

# the shipped models (reponet/weights/): the paired reproduction's pre-training stage, packaged
pretrained: install
	$(PY) -m reponet.paired --budget full --jobs 2 --package

# the first reproduction (RePoNet-semi vs -syn from scratch at 250 steps, before the rotation head
# trained): results/reproduction/, kept for the record; make reproduce-check re-scores it
reproduce-v1: install
	$(PY) -m reponet.reproduce --budget full --jobs 2 --force

# re-score the committed prediction CSVs of results/reproduction on their committed GT
reproduce-check: install
	$(PY) -m reponet.reproduce_check results/reproduction

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .hypothesis
