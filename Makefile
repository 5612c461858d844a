# Quick start: `make demo` then `make test`. Both create .venv when it is missing.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
STAMP  := $(VENV)/.installed

.PHONY: demo test bench results install clean

$(PY):
	$(PYTHON) -m venv $(VENV)

# the constraints file pins torch to the CPU build that lies on local disk (WHEELS). Where that folder exists,
# uv installs (parallel, byte-compiled: about 30 s against pip's 60-80 s) and takes torch from it; elsewhere,
# or if uv fails, pip does (its own configuration says where the CPU build lies)
WHEELS ?= /opt/wheels
$(STAMP): $(PY) pyproject.toml constraints.txt
	if [ -d "$(WHEELS)" ] && $(PIP) install -q uv && $(VENV)/bin/uv pip install -q --python $(PY) \
	    --find-links $(WHEELS) -c constraints.txt -e '.[test]' --compile-bytecode; then :; \
	else $(PIP) install -q --upgrade pip && $(PIP) install -q -c constraints.txt -e '.[test]'; fi
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/asvctl compare drl nmpc --trajectory sinusoid --seed 1 --estimator ekf --out out/demo --force
	$(VENV)/bin/asvctl report out/demo
	@echo "report: $(CURDIR)/out/demo/report.html"

# the suite on every core (pytest-xdist); the long tests go first (tests/conftest.py)
test: $(STAMP)
	$(PY) -m pytest -n auto

bench: $(STAMP)
	$(PY) benchmarks/bench_sim.py
	$(PY) benchmarks/bench_identify.py
	$(PY) benchmarks/bench_nmpc.py
	$(PY) benchmarks/bench_drl.py

# regenerate the numbers of docs/results.md (several minutes)
results: $(STAMP)
	$(PY) benchmarks/paper_table.py

clean:
	rm -rf $(VENV) out runs benchmarks/results *.egg-info
