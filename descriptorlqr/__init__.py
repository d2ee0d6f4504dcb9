"""descriptorlqr: Riccati-based boundary feedback for index-2 descriptor systems of incompressible flow.

Public API (python-control style)::

    from descriptorlqr import von_karman
    model = von_karman(level=1, Re=300)
    K, S, E = model.sys.lqr(lam=2)
"""

from ._version import __version__ as __version__
from .compensator import LQGCompensator, ReducedCompensator, lqg, reduce_lqg
from .equations.api import care, lqr
from .equations.bernoulli import bernoulli, stabilize
from .equations.dense import lqr_dense, verify
from .equations.filter import lqe
from .equations.lyapunov import lyap
from .errors import ControlArgument, ControlDimension, ConvergenceError, ShiftError, SolverError, StabilityError
from .flows.model import VonKarmanModel, von_karman
from .io import load_feedback, load_mtx, load_npz, load_result, save_feedback, save_mtx, save_npz, save_result
from .spectrum import finite_eigs, unstable_eigenpairs
from .system import DescriptorSystem

__all__ = [
    "bernoulli",
    "care",
    "LQGCompensator",
    "ReducedCompensator",
    "lqg",
    "reduce_lqg",
    "lqe",
    "lqr",
    "lqr_dense",
    "lyap",
    "stabilize",
    "verify",
    "ControlArgument",
    "ControlDimension",
    "ConvergenceError",
    "DescriptorSystem",
    "ShiftError",
    "SolverError",
    "StabilityError",
    "VonKarmanModel",
    "finite_eigs",
    "load_feedback",
    "load_mtx",
    "load_npz",
    "load_result",
    "save_feedback",
    "save_mtx",
    "save_npz",
    "save_result",
    "unstable_eigenpairs",
    "von_karman",
]
