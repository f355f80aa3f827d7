# Two commands on a fresh machine: `make train` (the main job on the embedded default) and `make test`.
# Both create/use the local virtualenv .venv. A torch already in the venv is kept; otherwise torch 2.13.0 is
# installed (a CPU build where the machine provides one; a GPU workstation may install its own CUDA torch first).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python

$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev,import,render,view]'
	touch $@

venv: $(VENV)/.installed

# Headless rendering without a display or a GPU: Mesa's EGL for hot_warp.render (MuJoCo's offscreen renderer; on the
# base image already) and Debian's Chromium for tests/test_view.py (Playwright drives it; its own browser download is
# never used). Installed where missing and apt-get can run (root, as on CI); elsewhere a note says what to install.
headless:
	@pkgs=""; \
	{ ldconfig -p 2>/dev/null || /sbin/ldconfig -p; } | grep -q 'libEGL_mesa.so' || pkgs="$$pkgs libegl1 libegl-mesa0 libgl1-mesa-dri"; \
	command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || pkgs="$$pkgs chromium"; \
	if [ -n "$$pkgs" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    { apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$pkgs >/dev/null 2>&1; } \
	      || echo "note: apt-get install$$pkgs failed: tests/test_render.py fails without EGL, tests/test_view.py skips without Chromium"; \
	  else echo "note: missing$$pkgs (apt-get install them): tests/test_render.py fails without EGL, tests/test_view.py skips without Chromium"; fi; \
	fi

train: $(VENV)/.installed
	$(PY) -m hot_warp.train

test: $(VENV)/.installed headless
	$(PY) -m pytest -q --durations=15

assets: $(VENV)/.installed
	$(PY) -m hot_warp.assets build

.PHONY: venv headless train test assets
