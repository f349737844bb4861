# The README's two commands: `make demo` and `make test`. Each sets up .venv on a fresh machine.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PYTEST_ARGS ?=

.PHONY: demo test lint format pytest setup browser-deps clean

setup: $(STAMP)

# torch 2.13.0 first, from this machine's disk (an unpinned torch would pull a CUDA build).
$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "torch==2.13.0"
	$(PY) -m pip install --quiet -e ".[train,serve,client,dev]"
	# lu-vp-detect declares the GUI OpenCV build; its real needs are already installed.
	$(PY) -m pip install --quiet --no-deps "lu-vp-detect==1.0.4"
	touch $(STAMP)

# Debian's chromium for the browser tests (playwright cannot download a browser here).
browser-deps:
	@if [ ! -x /usr/bin/chromium ]; then \
		if [ "$$(id -u)" = "0" ]; then \
			(apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
			|| echo "warning: could not install chromium; browser tests will skip"; \
		else echo "warning: /usr/bin/chromium missing and not root; browser tests will skip"; fi; \
	fi

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

pytest: $(STAMP) browser-deps
	$(PY) -m pytest $(PYTEST_ARGS)

test: lint pytest

demo: $(STAMP)
	$(PY) -m clients.demo

clean:
	rm -rf $(VENV) demo_out .pytest_cache .mypy_cache .ruff_cache
