# Two commands for a new user: `make demo` and `make test`. Both set up .venv first.
PYTHON ?= python3
# PyTorch's CPU wheels: with torch pinned in pyproject.toml, pip takes 2.13.0+cpu from here (or
# from a local wheel folder pip is configured with) rather than a multi-GB CUDA build.
TORCH_INDEX ?= https://download.pytorch.org/whl/cpu
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup demo test bench clean

setup: $(STAMP)

# Reinstall only when the project's metadata changes; the package itself is editable.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --extra-index-url $(TORCH_INDEX) -e '.[test]'
	touch $(STAMP)

demo: setup
	$(BIN)/gomp-data build --objects primitives --out out/demo --grasp-candidates 200
	$(BIN)/gomp-data inspect out/demo

test: setup
	$(BIN)/python -m pytest -q

clean:
	rm -rf out build dist *.egg-info
