# Everything runs inside .venv, created on first use with python3 -m venv.
# Dependencies are installed at the versions pinned in constraints.txt (the
# tested set); `make lock` re-resolves pyproject.toml's ranges and rewrites it.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
JOBS ?= 2
PIP_INSTALL := $(PY) -m pip install --progress-bar off --disable-pip-version-check
LINTED := src tests scripts

.PHONY: demo test readme-test lint fuzz bench browser-test lock wheel-round clean

$(STAMP): pyproject.toml constraints.txt
	@echo "mc-pin: creating $(VENV) and installing mc-pin (editable) with its test and lint tools at the versions of constraints.txt (about 2 minutes the first time)"
	@echo "mc-pin: [1/3] creating the virtual environment $(VENV)"
	test -x $(PY) || python3 -m venv $(VENV)
	@echo "mc-pin: [2/3] installing pip at its pinned version"
	$(PIP_INSTALL) -c constraints.txt pip
	@echo "mc-pin: [3/3] installing mc-pin and its dependencies (Pinocchio, CasADi, SciPy, matplotlib...; pip prints each package)"
	$(PIP_INSTALL) -c constraints.txt -e '.[test,lint]'
	touch $(STAMP)
	@echo "mc-pin: $(VENV) is ready ($$($(VENV)/bin/mc-pin --version))"

demo: $(STAMP)
	$(VENV)/bin/mc-pin paper-study --seeds 10 --jobs 2 --out out

test: $(STAMP)
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(PY) -m pytest -q -n $(JOBS)

# Every block of README.md, the slow ones too, at the sizes it gives (make test runs the quick ones).
readme-test: $(STAMP)
	MC_PIN_README_FULL=1 $(PY) -m pytest -q -s tests/test_readme.py

lint: $(STAMP)
	$(VENV)/bin/ruff check $(LINTED)
	$(VENV)/bin/mypy

fuzz: $(STAMP)
	MC_PIN_FUZZ_EXAMPLES=3000 MC_PIN_FUZZ_CLI_EXAMPLES=400 $(PY) -m pytest -q -m fuzz tests/test_fuzz.py

# Chromium from the Debian packages (as root, or with sudo), then the report page's browser tests.
browser-test: $(STAMP)
	command -v chromium >/dev/null || { $(if $(filter 0,$(shell id -u)),,sudo) apt-get update && $(if $(filter 0,$(shell id -u)),,sudo) apt-get install -y chromium; }
	$(PY) -m pytest -q -m browser tests/test_browser.py

bench: $(STAMP)
	$(PY) -m pytest -q -m bench -p no:xdist
	$(PY) scripts/bench_kinematics.py

# Build the wheel, install it into a fresh venv and run a calibration round from an empty folder.
wheel-round: $(STAMP)
	bash scripts/wheel_round.sh

# Re-resolve the dependency ranges of pyproject.toml in a scratch venv and pin the result.
lock:
	@echo "mc-pin: resolving pyproject.toml's dependency ranges in a scratch venv (.lock-venv)"
	rm -rf .lock-venv && python3 -m venv .lock-venv
	.lock-venv/bin/python -m pip install --progress-bar off --disable-pip-version-check --upgrade pip
	.lock-venv/bin/python -m pip install --progress-bar off --disable-pip-version-check '.[test,lint]'
	{ echo "# Pinned by 'make lock' on $$(.lock-venv/bin/python -V): the versions 'make' installs."; \
	  .lock-venv/bin/python -m pip freeze --all --exclude mc-pin; } > constraints.txt
	rm -rf .lock-venv
	@echo "mc-pin: wrote constraints.txt; commit it"

clean:
	rm -rf $(VENV) out .pytest_cache .lock-venv build dist
