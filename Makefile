# Everything runs inside .venv, created on first use with python3 -m venv.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
JOBS ?= 2

.PHONY: demo test fuzz bench browser-test clean

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/mc-pin paper-study --seeds 10 --jobs 2 --out out

test: $(STAMP)
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(PY) -m pytest -q -n $(JOBS)

fuzz: $(STAMP)
	MC_PIN_FUZZ_EXAMPLES=3000 MC_PIN_FUZZ_CLI_EXAMPLES=400 $(PY) -m pytest -q -m fuzz tests/test_fuzz.py

# Chromium from the Debian packages (as root, or with sudo), then the report page's browser tests.
browser-test: $(STAMP)
	command -v chromium >/dev/null || { $(if $(filter 0,$(shell id -u)),,sudo) apt-get update && $(if $(filter 0,$(shell id -u)),,sudo) apt-get install -y chromium; }
	$(PY) -m pytest -q -m browser tests/test_browser.py

bench: $(STAMP)
	$(PY) scripts/bench_kinematics.py

clean:
	rm -rf $(VENV) out .pytest_cache
