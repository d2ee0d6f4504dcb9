"""Importing descriptorlqr leaves the user's process as it was; the PARDISO adapter's assumptions hold."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from descriptorlqr.linalg import pardiso
from descriptorlqr.linalg.backends import available_backends

needs_pardiso = pytest.mark.skipif("pardiso" not in available_backends(), reason="MKL PARDISO not available")


def _run(code: str, **env) -> dict:
    """Run ``code`` in a fresh interpreter (``env`` added to a copy of ours) and return its JSON output."""
    full = {k: v for k, v in os.environ.items() if k not in ("MPLBACKEND", "OMP_WAIT_POLICY")}
    full.update(env)
    out = subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_importing_the_package_and_its_plotting_keeps_the_users_matplotlib_backend():
    code = ("import json, descriptorlqr, descriptorlqr.plotting, descriptorlqr.flows.simulate\n"
            "import matplotlib, matplotlib.pyplot\n"
            "print(json.dumps({'backend': matplotlib.get_backend()}))")
    assert _run(code, MPLBACKEND="svg")["backend"] == "svg"


def test_the_import_loads_no_python_control_matplotlib_or_gmsh():
    """The public names load on first use; python-control, matplotlib and gmsh cost seconds and only
    the dense methods, the plots and the mesh generator need them (``benchmarks/import_time.py``)."""
    code = ("import json, sys, descriptorlqr\n"
            "print(json.dumps({m: m in sys.modules for m in ('control', 'matplotlib', 'gmsh', 'scipy', 'skfem')}))")
    assert _run(code) == {"control": False, "matplotlib": False, "gmsh": False, "scipy": False, "skfem": False}


def test_the_solvers_load_without_the_flow_front_end():
    code = ("import json, sys\nfrom descriptorlqr import lqr, DescriptorSystem\n"
            "print(json.dumps({m: m in sys.modules for m in ('control', 'matplotlib', 'gmsh', 'skfem')}))")
    assert not any(_run(code).values())


def test_every_public_name_loads_from_its_module():
    import descriptorlqr

    for name in descriptorlqr.__all__:
        value = getattr(descriptorlqr, name)
        assert value.__name__ == name and value.__module__.startswith("descriptorlqr.")
    assert set(descriptorlqr.__all__) <= set(dir(descriptorlqr))
    with pytest.raises(AttributeError, match="no attribute 'lqrr'"):
        getattr(descriptorlqr, "lqrr")  # noqa: B009  (the attribute access is the test)


def test_solves_leave_the_openmp_environment_alone():
    """No ``OMP_WAIT_POLICY`` (or any OpenMP variable) is written to ``os.environ``, by the import
    or by a PARDISO solve."""
    code = ("import json, os, numpy as np, scipy.sparse as sp\n"
            "import descriptorlqr\n"
            "from descriptorlqr.linalg.backends import factorize, available_backends\n"
            "backend = available_backends()[0]\n"
            "x = factorize(2.0 * sp.eye(3000, format='csr'), backend).solve(np.ones(3000))\n"
            "print(json.dumps({'omp': sorted(k for k in os.environ if k.startswith('OMP_')), 'x': float(x[0])}))")
    out = _run(code)
    assert out["omp"] == [] and out["x"] == 0.5


@needs_pardiso
def test_the_pypardiso_attributes_the_adapter_uses_are_there():
    """``pardiso.py`` calls MKL through two private attributes of ``PyPardisoSolver``: a pypardiso
    release that renames them must fail here, not inside a solve."""
    from importlib import metadata

    from pypardiso import PyPardisoSolver

    solver = PyPardisoSolver()
    assert callable(solver._mkl_pardiso) and len(solver._mkl_pardiso.argtypes) == 16
    ctype, dtype = solver._pt_type
    assert np.dtype(dtype).itemsize == __import__("ctypes").sizeof(ctype) == 8
    low, high = pardiso.PYPARDISO_TESTED
    assert low <= pardiso._version_tuple(metadata.version("pypardiso")) < high
    assert pardiso.pardiso_entry() is not None


@needs_pardiso
def test_a_pypardiso_without_those_attributes_means_superlu(monkeypatch):
    import pypardiso

    class Renamed:  # a release whose private attributes moved
        pass

    monkeypatch.setattr(pypardiso, "PyPardisoSolver", Renamed)
    pardiso.pardiso_entry.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="does not have the attributes"):
            assert pardiso.pardiso_entry() is None
    finally:
        monkeypatch.undo()
        pardiso.pardiso_entry.cache_clear()
