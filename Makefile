# rfmnet — `make help` lists the targets.
PYTHON ?= python
TORCH_VERSION ?= 2.13.0
PYTEST_ARGS ?=

.DEFAULT_GOAL := help

.PHONY: help install test test-slow lint format data train bench bench-compare clean

help: ## Show this help.
	@grep -E '^[a-zA-Z_-]+:.*?## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*?## "}; {printf "  \033[36m%-10s\033[0m %s\n", $$1, $$2}'

install: ## Install torch $(TORCH_VERSION) (CPU build where available), then rfmnet with dev + synth extras.
	$(PYTHON) -m pip install "torch==$(TORCH_VERSION)"
	$(PYTHON) -m pip install -e ".[dev,synth]"

test: ## Run the test suite (fast tests; no network, no real datasets). "No tests" fails.
	@$(PYTHON) -m pytest -q -n 2 --dist loadfile $(PYTEST_ARGS); rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "pytest collected no tests" >&2; exit 1; fi; exit $$rc

test-slow: ## Run the slow tests too (soak runs, large meshes).
	$(PYTHON) -m pytest -q -m slow $(PYTEST_ARGS)

lint: ## Lint and check formatting with ruff.
	$(PYTHON) -m ruff check .
	$(PYTHON) -m ruff format --check .

format: ## Format and auto-fix with ruff.
	$(PYTHON) -m ruff format .
	$(PYTHON) -m ruff check --fix .

data: ## Generate the embedded human-bodies dataset into ./data (or $$RFMNET_DATA).
	$(PYTHON) -m rfmnet.data.humans

train: ## Train the default model (DiffusionNet + wavelet fmap on the embedded data).
	$(PYTHON) train.py

bench: ## Benchmarks: Sinkhorn / training step / preprocessing, naive vs optimized side by side.
	$(PYTHON) benchmarks/bench.py

bench-compare: ## Old commit vs this tree in one run: make bench-compare BASE=<rev>
	$(PYTHON) benchmarks/compare.py --base $(BASE)

clean: ## Remove build artefacts and caches of this checkout (not ~/.cache/rfmnet).
	rm -rf build dist *.egg-info src/*.egg-info .pytest_cache .ruff_cache .hypothesis
