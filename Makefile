# Two commands on a fresh machine: `make train` (set up, then train HTMNet on the built-in
# synthetic data) and `make test` (set up, then lint with ruff and run the test suite). The
# virtual environment is created in .venv the first time and reused after.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: install libusb train lint test test-fast bench clean-venv

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install -e ".[dev]"
	touch $@

install: libusb $(BIN)/.installed

# pyrealsense2 (the camera extra, which dev includes) loads the system library libusb-1.0:
# install the Debian package when it is missing (as root, else through sudo); quick when present.
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
libusb:
	@{ ldconfig -p 2>/dev/null || /sbin/ldconfig -p; } | grep -q 'libusb-1\.0\.so\.0' || { \
		echo "installing libusb-1.0-0 (the system library pyrealsense2 needs)"; \
		$(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq libusb-1.0-0; }

train: install
	$(BIN)/python train.py $(ARGS)

# Two pytest workers (pytest-xdist) keep both cores busy: most tests are single-threaded Python
# or small runs; each worker's torch then uses one thread (tests/helpers.TORCH_THREADS).
TEST_WORKERS ?= 2
lint: install
	$(BIN)/ruff check .

test: lint
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist worksteal $(ARGS)

# the edit-run loop: the tests not marked slow (end-to-end runs), in under two minutes
test-fast: lint
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist worksteal -m "not slow" $(ARGS)

bench: install
	$(BIN)/python bench.py $(ARGS)

clean-venv:
	rm -rf $(VENV)
