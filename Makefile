# Two commands for a new user: `make demo` and `make test`. Both set up .venv first.
PYTHON ?= python3
# PyTorch first, from its CPU index (2.13.0+cpu sorts above PyPI's CUDA 2.13.0), so a CPU machine
# never pulls a multi-GB CUDA build; only torch itself is looked up there (its dependencies and
# everything else come from the usual index in the second step). TORCH must match constraints.txt.
TORCH       ?= torch==2.13.0
TORCH_INDEX ?= https://download.pytorch.org/whl/cpu
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup demo test clean

setup: $(STAMP)

# Reinstall only when the project's metadata or pinned versions change; the package itself is
# editable. constraints.txt pins the libraries that decide a build's bytes (it says why).
$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --retries 1 --no-deps --extra-index-url $(TORCH_INDEX) '$(TORCH)'
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test,ray]'
	touch $(STAMP)

demo: setup
	$(BIN)/gomp-data build --objects primitives --out out/demo --grasp-candidates 200
	$(BIN)/gomp-data inspect out/demo

test: setup
	$(BIN)/python -m pytest -q

clean:
	rm -rf out build dist *.egg-info
