# The two commands of the README:  `make demo`  and  `make test`.
# Both install what they need first (into the active Python; use a venv if you like).
# CPU machines get the CPU build of torch from the local wheel cache / PyPI; on a GPU machine
# install the CUDA build of torch you want first (or `make TORCH=torch ...`): an importable torch
# is kept as it is.
PY ?= python3
TORCH ?= torch==2.13.0

.PHONY: install demo test bench

install:
	@$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install -q "$(TORCH)"
	@$(PY) -m pip install -q -e ".[dev]"

demo: install
	$(PY) -m denserradar demo

test: install
	$(PY) -m pytest -n 2 --dist loadfile tests

bench: install
	$(PY) benchmarks/run_all.py
