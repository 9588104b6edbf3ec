# mmv: `make demo` sets everything up and runs the main job on the built-in simulator;
# `make test` sets everything up and runs the tests (CI runs exactly this, via .ci/run).

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.mmv-installed
DEMO   := out/demo
SYSTEM_PACKAGES := libusb-1.0-0 libgomp1 libgl1

.PHONY: setup system-deps browser-deps demo test test-latest lock lint typecheck clean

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

# uv installs exactly what uv.lock holds. It bootstraps itself: pip, inside the new venv, installs
# the uv that the lock pins, checked against the lock's hashes, and `uv sync --locked` then makes
# the venv the lock (pip goes, being in no lock). UV_PYTHON_DOWNLOADS=never: the venv's Python
# is the one named by PYTHON, never one uv fetches.
export UV_PYTHON_DOWNLOADS := never
export UV_LINK_MODE := copy
UV := $(BIN)/uv

$(UV): | system-deps
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@$(BIN)/python -c "$$UV_PIN" uv.lock > $(VENV)/uv-pin.txt
	$(BIN)/python -m pip install --quiet --no-deps --require-hashes -r $(VENV)/uv-pin.txt

$(STAMP): pyproject.toml uv.lock | $(UV)
	@$(UV) sync --locked --extra test --quiet || { \
	  echo "mmv setup: the locked environment (uv.lock) does not install on $$($(BIN)/python --version)."; \
	  echo "It is locked for Python 3.10 to 3.14 on Linux x86-64 and arm64. Install one of those"; \
	  echo "(on Debian/Ubuntu: sudo apt-get install -y python3.12 python3.12-venv), then run:"; \
	  echo "  make clean setup PYTHON=python3.12"; exit 1; }
	@# A venv made by Python's venv module comes with pip (and setuptools before 3.12), which
	@# uv keeps as seed packages: they are in no lock, so they go.
	@$(UV) pip uninstall --quiet --python $(BIN)/python pip setuptools wheel 2>/dev/null || true
	@touch $(STAMP)

# Refresh the lock to the newest versions pyproject.toml's ranges allow; commit it once the
# suite passes on it (`make test`).
lock: $(UV)
	$(UV) lock --upgrade

# The suite in a throw-away environment of the newest versions the ranges allow, ignoring the
# lock: what `make lock` would bring, tried before anyone commits it.
test-latest: $(UV) browser-deps
	@tmp=$$(mktemp -d) && trap 'rm -rf "$$tmp"' EXIT && \
	$(UV) venv --quiet --python $(BIN)/python "$$tmp/venv" && \
	VIRTUAL_ENV="$$tmp/venv" $(UV) pip install --quiet --upgrade -e '.[test]' && \
	VIRTUAL_ENV="$$tmp/venv" $(UV) pip list --format freeze | grep -v '^mmv' > "$$tmp/versions.txt" && \
	echo "mmv test-latest: $$(tr '\n' ' ' < "$$tmp/versions.txt")" && \
	"$$tmp/venv/bin/ruff" check . && "$$tmp/venv/bin/mypy" && \
	MMV_UNLOCKED=1 "$$tmp/venv/bin/python" -m pytest -q -p no:cacheprovider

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

# The pinned uv of uv.lock as a pip requirement with its hashes (a regular expression, not a TOML
# reader: Python 3.10 has none, and the venv holds nothing yet).
define UV_PIN
import re, sys
lock = open(sys.argv[1]).read()
m = re.search(r'\[\[package\]\]\nname = "uv"\nversion = "([^"]+)"(.*?)\n\n', lock, re.S)
if not m:
    sys.exit("mmv setup: uv.lock pins no uv; run make lock")
hashes = re.findall(r'hash = "(sha256:[0-9a-f]+)"', m.group(2))
print(f"uv=={m.group(1)} " + " ".join(f"--hash={h}" for h in hashes))
endef
export UV_PIN
