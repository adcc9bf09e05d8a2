# Two commands on a fresh Debian machine with Python 3.11: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.oins-installed
APT_PACKAGES := libosmesa6 libgl1 libusb-1.0-0
# the report's browser test (tests/scenarios/test_report.py) opens report.html in headless Chromium
TEST_APT_PACKAGES := chromium
OUT ?= out/demo
SCENARIO ?= demo
export PYOPENGL_PLATFORM ?= osmesa

.PHONY: run test setup sysdeps testdeps clean

setup: $(STAMP)

sysdeps:
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  SUDO=""; [ "$$(id -u)" -ne 0 ] && SUDO=sudo; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi

testdeps:
	@missing=""; for p in $(TEST_APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages for the tests:$$missing"; \
	  SUDO=""; [ "$$(id -u)" -ne 0 ] && SUDO=sudo; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing \
	    || echo "could not install$$missing: the browser test is skipped (the HTML parser tests still run)"; \
	fi

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(VENV)/bin/python sysdeps
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev,kornia,dask]"
	touch $(STAMP)

run: sysdeps $(STAMP)
	$(VENV)/bin/oins fly $(SCENARIO) --out $(OUT)

test: sysdeps testdeps $(STAMP)
	$(PY) -m pytest -n 2 -q

clean:
	rm -rf $(VENV) out
