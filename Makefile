VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# the docs tools are installed by their own stamp, so `make test` neither needs nor reinstalls them
DOCS_STAMP := $(VENV)/.installed-docs
NOTEBOOKS_STAMP := $(VENV)/.installed-notebooks

.PHONY: demo test test-slow lint bench docs notebooks clean mpi-env test-mpi

# The MPI environment (backend='petsc'): Debian's PETSc 3.18 with MUMPS and Open MPI, for Debian's
# /usr/bin/python3, in a venv that sees its packages and keeps NumPy below 2 (requirements/mpi.txt
# says why slycot is not in it).  The Debian packages are installed when missing (needs root).
MPI_VENV ?= .venv-mpi
MPI_STAMP := $(MPI_VENV)/.installed
DEBIAN_PETSC := /usr/lib/petscdir/petsc3.18/x86_64-linux-gnu-real
# libopenblas0-pthread: without it Debian's MUMPS runs on the reference BLAS, its factorisations and
# solves a few times slower (docs/benchmarks.md, MUMPS through PETSc)
DEBIAN_PACKAGES := python3-petsc4py python3-mpi4py openmpi-bin python3-venv libopenblas0-pthread
DEBIAN_OPENBLAS := /usr/lib/x86_64-linux-gnu/openblas-pthread/libblas.so.3
# one BLAS thread per rank: ranks with a BLAS thread per core each oversubscribe the cores (docs/benchmarks.md)
MPIRUN := OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 OMPI_ALLOW_RUN_AS_ROOT=1 \
  OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1 mpirun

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

$(MPI_STAMP): pyproject.toml requirements/mpi.txt requirements/mpi-constraints.txt
	test -d $(DEBIAN_PETSC)/lib/python3/dist-packages/petsc4py && test -e $(DEBIAN_OPENBLAS) && command -v mpirun >/dev/null || \
	  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $(DEBIAN_PACKAGES); }
	/usr/bin/python3 -m venv --system-site-packages $(MPI_VENV)
	echo $(DEBIAN_PETSC)/lib/python3/dist-packages > $$($(MPI_VENV)/bin/python -c 'import site; print(site.getsitepackages()[0])')/debian-petsc.pth
	$(MPI_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(MPI_VENV)/bin/python -m pip install --quiet -c requirements/mpi-constraints.txt -r requirements/mpi.txt
	$(MPI_VENV)/bin/python -m pip install --quiet --no-deps -e .
	$(MPI_VENV)/bin/python -c 'from descriptorlqr.linalg.petsc import petsc_available; assert petsc_available()'
	touch $(MPI_STAMP)

mpi-env: $(MPI_STAMP)

# the PETSc tests on one rank, then on two
test-mpi: $(MPI_STAMP)
	$(MPI_VENV)/bin/python -m pytest -q -p no:cacheprovider tests/mpi
	$(MPIRUN) -n 2 $(MPI_VENV)/bin/python -m pytest -q -p no:cacheprovider tests/mpi

clean:
	rm -rf out .pytest_cache docs/generated
