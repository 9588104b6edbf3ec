# mmv: `make demo` sets everything up and runs the main job on the built-in simulator;
# `make test` sets everything up and runs the tests (CI runs exactly this, via .ci/run).

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.mmv-installed
DEMO   := out/demo
SYSTEM_PACKAGES := libusb-1.0-0 libgomp1 libgl1

.PHONY: setup system-deps browser-deps demo test lint typecheck clean

setup: $(STAMP)

# Open3D loads libusb, libgomp and libGL at import. Install them when we may (root with
# apt-get); otherwise say exactly what to run, and stop.
system-deps:
	@missing=""; \
	command -v dpkg-query >/dev/null 2>&1 || \
	  echo "mmv setup: not a Debian/Ubuntu system; make sure libusb-1.0, libgomp and libGL are installed"; \
	command -v dpkg-query >/dev/null 2>&1 && for p in $(SYSTEM_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' "$$p" 2>/dev/null | grep -q 'install ok installed' || missing="$$missing $$p"; \
	done; \
	if ! $(PYTHON) -c 'import ensurepip, venv' >/dev/null 2>&1; then missing="$$missing python3-venv"; fi; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "mmv setup: installing system packages:$$missing"; \
	    DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
	    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null || exit 1; \
	  else \
	    echo "mmv setup: missing system packages:$$missing"; \
	    echo "run:  sudo apt-get install -y$$missing"; \
	    echo "then run make again."; \
	    exit 1; \
	  fi; \
	fi
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 10) else 1)' || \
	  { echo "mmv setup: Python 3.10 or newer is needed (found $$($(PYTHON) --version))"; exit 1; }

$(STAMP): pyproject.toml | system-deps
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	@# open3d and open3d-cpu hold the same files: where pyproject takes open3d-cpu, a venv
	@# made with open3d gives it up first rather than have both write one folder.
	@if $(BIN)/python -c 'import platform, sys; sys.exit(sys.platform != "linux" or platform.machine() != "x86_64")' \
	    && $(BIN)/python -m pip show open3d >/dev/null 2>&1; then \
	  $(BIN)/python -m pip uninstall --quiet -y open3d; fi
	$(BIN)/python -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

demo: setup
	rm -rf $(DEMO)
	$(BIN)/mmv simulate $(DEMO) --seed 7
	$(BIN)/mmv calibrate $(DEMO) -o $(DEMO)/calibration.json
	$(BIN)/mmv compare $(DEMO)/calibration.json $(DEMO)/truth.json
	$(BIN)/mmv measure $(DEMO) --calibration $(DEMO)/calibration.json -o $(DEMO)/measurement.json --ply $(DEMO)/points.ply
	$(BIN)/mmv report $(DEMO) -o $(DEMO)/report.html
	@echo "report: $(DEMO)/report.html"

lint: setup
	$(BIN)/ruff check .

# The library and the CLI ship py.typed: their annotations are checked ([tool.mypy]).
typecheck: setup
	$(BIN)/mypy

# The browser test renders the report in Debian's chromium: install it when we may (root with
# apt-get); otherwise say what to run (the test is then skipped, and says why).
browser-deps:
	@if command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  echo "mmv test: installing chromium for the browser test"; \
	  DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null || \
	  echo "mmv test: could not install chromium; the browser test will be skipped"; \
	else \
	  echo "mmv test: chromium not found; the browser test will be skipped."; \
	  echo "run:  sudo apt-get install -y chromium"; \
	fi

test: setup lint typecheck browser-deps
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) out .pytest_cache
