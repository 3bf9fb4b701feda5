# Everything installs from the project's own files into .venv.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup run predict test bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# CPU wheel first: any looser torch requirement would pull a multi-GB CUDA build
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[dev,ray]"
	touch $(STAMP)

run: setup
	$(VENV)/bin/retread run pick_place --method auto --episodes 100

predict: setup
	$(VENV)/bin/retread predict pick_place

test: setup
	$(VENV)/bin/pytest -q

clean:
	rm -rf $(VENV) build *.egg-info
