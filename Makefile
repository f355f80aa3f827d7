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

# Headless Chromium for tests/test_view.py: Debian's package (Playwright drives it; its own browser download is never
# used). Installed where it is missing and apt-get can run (root, as on CI); elsewhere the browser test skips.
browser:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || \
	  { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium >/dev/null; } || \
	  echo "note: no Chromium (apt-get install chromium, or make browser as root): tests/test_view.py will skip"

train: $(VENV)/.installed
	$(PY) -m hot_warp.train

test: $(VENV)/.installed browser
	$(PY) -m pytest -q --durations=15

assets: $(VENV)/.installed
	$(PY) -m hot_warp.assets build

.PHONY: venv browser train test assets
