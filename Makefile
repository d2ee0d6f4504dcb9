VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# the docs tools are installed by their own stamp, so `make test` neither needs nor reinstalls them
DOCS_STAMP := $(VENV)/.installed-docs
NOTEBOOKS_STAMP := $(VENV)/.installed-notebooks

.PHONY: demo test test-slow lint bench docs notebooks clean

$(PY):
	python3 -m venv $(VENV)

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

$(DOCS_STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[docs]'
	touch $(DOCS_STAMP)

$(NOTEBOOKS_STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[notebooks]'
	touch $(NOTEBOOKS_STAMP)

demo: $(STAMP)
	$(VENV)/bin/descriptorlqr demo

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	$(PY) benchmarks/lqr_levels.py

# API reference and guide as HTML: out/docs/html/index.html.  The autosummary pages are made
# anew each time (docs/generated is not tracked), so a removed name leaves no stale page.
docs: $(DOCS_STAMP)
	rm -rf docs/generated
	$(VENV)/bin/sphinx-build -W --keep-going -b html docs out/docs/html

# JupyterLab on the teaching notebooks (notebooks/), in the same .venv
notebooks: $(NOTEBOOKS_STAMP)
	$(VENV)/bin/jupyter lab notebooks/

clean:
	rm -rf out .pytest_cache docs/generated
