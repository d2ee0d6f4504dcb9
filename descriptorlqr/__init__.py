"""descriptorlqr: Riccati-based boundary feedback for index-2 descriptor systems of incompressible flow.

Public API (python-control style)::

    from descriptorlqr import von_karman
    model = von_karman(level=1, Re=300)
    K, S, E = model.sys.lqr(lam=2)

The public names are loaded on first use (PEP 562 module ``__getattr__``): ``import descriptorlqr``
loads only the version, ``descriptorlqr.lqr`` the solvers (NumPy and SciPy), and
``descriptorlqr.von_karman`` the flow front end (scikit-fem; gmsh when a mesh is generated).  The
functions that take a system are those of :mod:`descriptorlqr.interop`, which also take
python-control's objects and call forms.
"""

import importlib
import logging

from ._version import __version__ as __version__

# a library adds no handler of its own: its INFO lines reach the application's logging set-up, and
# without one nothing reaches logging's last-resort handler (warnings for the user go through ``warnings``)
logging.getLogger(__name__).addHandler(logging.NullHandler())

_HOME = {
    "LQGCompensator": "compensator",
    "ReducedCompensator": "compensator",
    "lqg": "interop",
    "reduce_lqg": "interop",
    "care": "interop",
    "lqr": "interop",
    "bernoulli": "interop",
    "stabilize": "interop",
    "lqr_dense": "interop",
    "verify": "interop",
    "lqe": "interop",
    "lyap": "interop",
    "ControlArgument": "errors",
    "ControlDimension": "errors",
    "ConvergenceError": "errors",
    "ShiftError": "errors",
    "SolverError": "errors",
    "StabilityError": "errors",
    "FlowModel": "flows.model",
    "FlowSetup": "flows.builder",
    "Parabolic": "flows.builder",
    "build_flow_model": "flows.builder",
    "cylinder": "flows.cylinder",
    "von_karman": "flows.von_karman",
    "load_feedback": "io",
    "load_mtx": "io",
    "load_npz": "io",
    "load_result": "io",
    "save_feedback": "io",
    "save_mtx": "io",
    "save_npz": "io",
    "save_result": "io",
    "finite_eigs": "interop",
    "unstable_eigenpairs": "interop",
    "DescriptorSystem": "system",
}

__all__ = sorted(_HOME, key=str.lower)


def __getattr__(name: str):
    """Load a public name from the module that defines it, once."""
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOME))
