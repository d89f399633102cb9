# One command each: `make demo` runs the main job, `make test` the test suite.
# Both create the local virtual environment .venv on first use.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	# The CPU wheel of this exact version is already on these machines; any
	# other torch spec would download a multi-GB CUDA build.
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet "setuptools>=68" wheel
	$(PY) -m pip install --quiet -e ".[dev,sim,baseline,adapt,pcap,ros,pcd,onnx,view,evo,ros2]"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/lidarodom demo --out demo_out

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/ruff format --check src tests benchmarks

# Lint, the built wheel installed in a fresh venv outside the checkout (.ci/wheel_smoke.sh), the suite.
# The tests that train a network run a second time as on a CPU without bf16:
# precision "auto" then resolves to fp32, so both paths are tested wherever CI runs.  Only
# training reads the bf16 flag (training/runtime.py); inference, export and adapt (its fit is
# fp32 always) take the same path either way, so their tests run once.
BF16_OFF_TESTS := tests/training tests/models tests/test_demo.py tests/live/test_end_to_end_truth.py

test: lint
	bash .ci/wheel_smoke.sh $(PY)
	$(PY) -m pytest -q
	LIDARODOM_DISABLE_BF16=1 $(PY) -m pytest -q $(BF16_OFF_TESTS)

# The fast loop while developing: everything but the tests marked slow (training, simulation, the
# demo, KISS-ICP, real processes); about a minute and a half on 2 cores. CI runs `make test`.
test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) demo_out .pytest_cache
