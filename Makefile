# Two commands on a fresh Debian machine with Python 3.11: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.oins-installed
APT_PACKAGES := libosmesa6 libgl1 libusb-1.0-0
OUT ?= out/demo
SCENARIO ?= demo
export PYOPENGL_PLATFORM ?= osmesa

.PHONY: run test setup sysdeps clean

setup: $(STAMP)

sysdeps:
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  SUDO=""; [ "$$(id -u)" -ne 0 ] && SUDO=sudo; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(VENV)/bin/python sysdeps
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev,kornia]"
	touch $(STAMP)

run: sysdeps $(STAMP)
	$(VENV)/bin/oins fly $(SCENARIO) --out $(OUT)

test: sysdeps $(STAMP)
	$(PY) -m pytest -n 2 -q

clean:
	rm -rf $(VENV) out
