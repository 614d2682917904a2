# lhd-taichi: two commands set everything up on a fresh Debian machine.
#   make demo   - system packages + virtualenv (when missing), then the loading demo
#   make test   - system packages + virtualenv (when missing), then the test suite
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
APT_PKGS := libusb-1.0-0 libvulkan1 mesa-vulkan-drivers libgl1 libgomp1
OUT ?= out/demo
export TI_OFFLINE_CACHE_FILE_PATH := $(CURDIR)/.cache/taichi
export MPLBACKEND := Agg

.PHONY: demo test bench sysdeps venv clean

sysdeps:
	@missing=""; for p in $(APT_PKGS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  SUDO=""; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends $$missing >/dev/null; \
	fi

$(STAMP): pyproject.toml
	@[ -x $(BIN)/python ] || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip 2>&1 | grep -v '^WARNING: Location' || true
	$(BIN)/python -m pip install -q -e ".[test,viewer,ray]" 2>&1 | grep -v '^WARNING: Location' || true
	$(BIN)/python -c "import soil_mpm, vehicle, lhd_taichi, hrl, taichi, pybullet, open3d, torch, gymnasium, rsl_rl, threadpoolctl"
	@touch $(STAMP)

venv: sysdeps $(STAMP)

demo: venv
	$(BIN)/lhd demo --out $(OUT)

test: venv
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder tests

bench: venv
	$(BIN)/lhd bench soil
	$(BIN)/lhd bench vehicle
	$(BIN)/lhd bench env

clean:
	rm -rf $(VENV) .cache out
