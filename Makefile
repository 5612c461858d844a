# Quick start: `make demo` then `make test`. Both create .venv when it is missing.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
STAMP  := $(VENV)/.installed

.PHONY: demo test bench results install clean

$(PY):
	$(PYTHON) -m venv $(VENV)

# the constraints file pins the CPU build of torch that lies on local disk
$(STAMP): $(PY) pyproject.toml constraints.txt
	$(PIP) install -q --upgrade pip
	$(PIP) install -q --no-compile -c constraints.txt -e '.[test]'
	-$(PY) -m compileall -q -j 0 $(VENV)/lib > /dev/null  # on every core (pip compiles on one); a file that does not compile is left as pip leaves it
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
