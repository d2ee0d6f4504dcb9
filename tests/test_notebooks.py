"""The teaching notebooks in ``notebooks/`` run from top to bottom; their ``assert`` cells are the test.

Each notebook is executed in a fresh ipykernel by nbclient, in the ``notebooks/`` folder (where
Jupyter starts a notebook's kernel) and with this checkout first on ``PYTHONPATH``, so that the
kernel imports this tree's ``descriptorlqr`` even where another copy is installed.  Outputs are
not written back: the notebooks stay committed without outputs, which is checked too.  Each run
time is printed (``pytest -s``) and recorded in ``out/notebooks/run_times.json``.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
RUN_TIMES = ROOT / "out" / "notebooks" / "run_times.json"
#: Seconds one cell may take before the run counts as hung.
CELL_TIMEOUT = 600

#: Every notebook, with the marks of its test (``slow``: measured above ~20 s on the 2-core machine).
CASES = {
    "01_from_control_lqr.ipynb": (),
    "02_vortex_street.ipynb": (pytest.mark.slow,),  # the dense CARE of the 893-state cross-check: ~20 s alone
    "03_closed_loop_lqg.ipynb": (pytest.mark.slow,),  # two Riccati solves and four nonlinear runs: ~45 s
}


def test_every_notebook_is_tested():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_notebook_is_committed_without_outputs(name):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbformat.validate(nb)
    code = [cell for cell in nb.cells if cell.cell_type == "code"]
    assert code, f"{name} has no code cells"
    dirty = [i for i, cell in enumerate(nb.cells)
             if cell.cell_type == "code" and (cell.outputs or cell.execution_count is not None)]
    assert not dirty, f"{name}: cells {dirty} have outputs; clear them before committing"


def _record(name: str, seconds: float) -> None:
    RUN_TIMES.parent.mkdir(parents=True, exist_ok=True)
    times = json.loads(RUN_TIMES.read_text()) if RUN_TIMES.exists() else {}
    times[name] = round(seconds, 1)
    RUN_TIMES.write_text(json.dumps(times, indent=2, sort_keys=True) + "\n")


@pytest.mark.parametrize("name", [pytest.param(name, marks=marks) for name, marks in sorted(CASES.items())])
def test_notebook_runs(name, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell("import descriptorlqr\nprint(descriptorlqr.__file__)"))
    client = NotebookClient(nb, timeout=CELL_TIMEOUT, resources={"metadata": {"path": str(NOTEBOOKS)}})
    t0 = time.perf_counter()
    client.execute()  # raises CellExecutionError with the failing cell and its traceback
    seconds = time.perf_counter() - t0  # the appended cell takes milliseconds
    _record(name, seconds)
    print(f"\n{name}: {seconds:.1f} s")
    imported = Path(nb.cells[-1].outputs[0]["text"].strip())
    assert imported == ROOT / "descriptorlqr" / "__init__.py", f"the kernel imported {imported}"
