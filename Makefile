# Two commands on a fresh machine: `make train` (the main job on the embedded default) and `make test`.
# Both create/use the local virtualenv .venv. A torch already in the venv is kept; otherwise torch 2.13.0 is
# installed (a CPU build where the machine provides one; a GPU workstation may install its own CUDA torch first).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python

$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev,import]'
	touch $@

venv: $(VENV)/.installed

train: $(VENV)/.installed
	$(PY) -m hot_warp.train

test: $(VENV)/.installed
	$(PY) -m pytest -q --durations=15

assets: $(VENV)/.installed
	$(PY) -m hot_warp.assets build

.PHONY: venv train test assets
