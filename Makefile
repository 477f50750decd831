# Two commands on a fresh machine: `make train` (set up, then train HTMNet on the built-in
# synthetic data) and `make test` (set up, then run the test suite). The virtual environment is
# created in .venv the first time and reused after.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: install train test bench clean-venv

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install -e ".[dev]"
	touch $@

install: $(BIN)/.installed

train: install
	$(BIN)/python train.py $(ARGS)

test: install
	$(BIN)/python -m pytest $(ARGS)

bench: install
	$(BIN)/python bench.py $(ARGS)

clean-venv:
	rm -rf $(VENV)
