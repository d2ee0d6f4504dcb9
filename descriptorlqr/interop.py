"""python-control's objects and call forms: the front end of the public functions that take a system.

The solvers (:mod:`descriptorlqr.equations`, :mod:`descriptorlqr.spectrum`, ...) work on a
:class:`~descriptorlqr.system.DescriptorSystem`.  The public functions of the package are the
versions here, which also take

* a continuous-time python-control ``StateSpace`` wherever a system is (:func:`as_system`: the
  ODE with ``M = I``; a discrete-time one, a transfer function or something else are refused by
  name);
* python-control's matrix forms ``lqr(A, B, Q, R[, N])``, ``care(A, B, Q[, R, S, E])`` and
  ``lqe(A, G, C, QN, RN[, NN])``.

Given matrices or a ``StateSpace`` they answer as python-control does, with the dense Riccati
solution ``X`` (or ``P``) in the place of the low-rank factor.

Examples
--------
>>> import numpy as np
>>> K, X, E = lqr([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.eye(2), 1.0)
>>> np.round(K, 6), np.round(X, 6)
(array([[1.      , 1.732051]]), array([[1.732051, 1.      ],
       [1.      , 1.732051]]))
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp

from .compensator import lqg as _lqg
from .compensator import reduce_lqg as _reduce_lqg
from .equations.api import care as _care
from .equations.api import lqr as _lqr
from .equations.bernoulli import bernoulli as _bernoulli
from .equations.bernoulli import stabilize as _stabilize
from .equations.dense import lqr_dense as _lqr_dense
from .equations.dense import verify as _verify
from .equations.filter import lqe as _lqe
from .equations.lyapunov import lyap as _lyap
from .equations.results import LQRResult
from .errors import ControlArgument, ControlDimension
from .spectrum import finite_eigs as _finite_eigs
from .spectrum import unstable_eigenpairs as _unstable_eigenpairs
from .system import DescriptorSystem

__all__ = ["as_system", "is_system", "lqr", "care", "lqe", "lyap", "bernoulli", "stabilize", "finite_eigs",
           "unstable_eigenpairs", "lqr_dense", "verify", "lqg", "reduce_lqg", "dense_solution"]


def _is_statespace(obj) -> bool:
    return all(hasattr(obj, name) for name in ("A", "B", "C", "D", "dt")) and not sp.issparse(obj)


def _is_lti(obj) -> bool:
    return all(hasattr(obj, name) for name in ("ninputs", "noutputs", "dt", "poles"))


def is_system(obj) -> bool:
    """Whether ``obj`` is a system (a ``DescriptorSystem`` or a python-control LTI object), not a matrix.

    Parameters
    ----------
    obj : object
        A first argument of ``lqr``, ``care`` or ``lqe``.

    Returns
    -------
    bool
        ``True`` for a system, ``False`` for the matrix form's ``A`` (or anything else).

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> is_system(random_ode(4)), is_system(np.eye(4))
    (True, False)
    """
    return isinstance(obj, DescriptorSystem) or _is_statespace(obj) or _is_lti(obj)


def as_system(obj, name: str = "sys") -> DescriptorSystem:
    """``obj`` as a :class:`~descriptorlqr.system.DescriptorSystem`: itself, or a ``StateSpace`` converted.

    Parameters
    ----------
    obj : DescriptorSystem or control.StateSpace
        The system.
    name : str
        The argument's name, for the messages.

    Returns
    -------
    DescriptorSystem
        ``obj`` itself, or the ODE of the continuous-time ``StateSpace`` (``M = I``, no pressure).

    Raises
    ------
    ControlArgument
        If ``obj`` is a discrete-time system, another kind of LTI object (a transfer function), a
        flow model (whose system is ``model.sys``), or not a system at all.

    Examples
    --------
    >>> import control
    >>> as_system(control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])).nstates
    1
    """
    if isinstance(obj, DescriptorSystem):
        return obj
    if _is_statespace(obj) or _is_lti(obj):
        dt = getattr(obj, "dt", 0)
        if dt not in (0, None) and dt is not False:
            raise ControlArgument(f"{name} is a discrete-time system (dt = {dt}): descriptorlqr solves the "
                                  f"continuous-time equations of descriptor systems; python-control's dlqr, dlqe "
                                  f"and dare solve the discrete-time ones")
        if not _is_statespace(obj):
            raise ControlArgument(f"{name} must be in state-space form, got a {type(obj).__name__} "
                                  f"(control.ss converts it)")
        return DescriptorSystem.from_statespace(obj)
    if isinstance(getattr(obj, "sys", None), DescriptorSystem):
        raise ControlArgument(f"{name} must be a system: this {type(obj).__name__} holds one as .sys")
    raise ControlArgument(f"{name} must be a DescriptorSystem or a python-control StateSpace, "
                          f"got {type(obj).__name__}")


def _matrix(name: str, value):
    """A real 2-D array of a matrix argument (numbers become 1 × 1, as in python-control); sparse ones stay."""
    if sp.issparse(value):
        return value
    try:
        out = np.array(value, dtype=float, ndmin=2)
    except (TypeError, ValueError) as exc:
        raise ControlArgument(f"{name} could not be converted to a real matrix: {exc}") from None
    if out.ndim != 2:
        raise ControlArgument(f"{name} must be a matrix (2-D), got {out.ndim} dimensions")
    return out


def _matrix_like(obj) -> bool:
    return sp.issparse(obj) or isinstance(obj, np.ndarray | list | tuple | int | float | np.number)


def _split(func: str, args: tuple, system_part: int, forms: str):
    """``(sys or None, the positional arguments after the system part, python-control form?)`` of ``func(*args)``."""
    if not args:
        raise ControlArgument(f"{func}() needs a system: {forms}")
    if is_system(args[0]):
        return as_system(args[0]), args[1:], not isinstance(args[0], DescriptorSystem)
    if not _matrix_like(args[0]):
        as_system(args[0])  # refuses it by name
    if len(args) < system_part:
        raise ControlArgument(f"{func}() was given {len(args)} positional argument(s) and no system: {forms}")
    return None, args[system_part:], True


def _at_most(func: str, rest: tuple, count: int, forms: str) -> None:
    if len(rest) > count:
        raise ControlArgument(f"{func}() takes at most {count} weight(s) after the system, got {len(rest)}: {forms}")


def _ode(A, B, C=None, M=None) -> DescriptorSystem:
    A = _matrix("A", A)
    C = np.zeros((1, A.shape[0])) if C is None else C  # the weights are Q's: the outputs play no part
    return DescriptorSystem.from_arrays(A, _matrix("B", B), C, M=M)


def dense_solution(S, n: int) -> np.ndarray:
    """The dense ``X = Z Zᵀ`` of a low-rank factor: python-control's ``X``.

    Parameters
    ----------
    S : LowRankFactor or None
        The factor a solver returned.
    n : int
        Rows of ``X`` (for a factor of no columns).

    Returns
    -------
    ndarray, (n, n)
        ``X``.

    Raises
    ------
    ControlArgument
        If there is no factor (``factor=False``).

    Examples
    --------
    >>> from descriptorlqr.linalg.lowrank import LowRankFactor
    >>> dense_solution(LowRankFactor(np.ones((2, 1))), 2).tolist()
    [[1.0, 1.0], [1.0, 1.0]]
    """
    if S is None:
        raise ControlArgument("python-control's answer includes the dense X: factor=False keeps none")
    Z = S.Z
    return Z @ Z.T if Z.shape[1] else np.zeros((n, n))


def _python_controls(res: LQRResult, n: int) -> LQRResult:
    return LQRResult(res.K, dense_solution(res.S, n), res.E, res.history)


@functools.wraps(_lqr)
def lqr(*args, **kwargs):
    forms = "lqr(sys, Q, R[, N]) or lqr(A, B, Q, R[, N])"
    sys, rest, python_control = _split("lqr", args, 2, forms)
    _at_most("lqr", rest, 3, forms)
    sys = _ode(args[0], args[1]) if sys is None else sys
    res = _lqr(sys, *rest, **kwargs)
    return _python_controls(res, res.K.shape[1]) if python_control else res


@functools.wraps(_care)
def care(*args, E=None, **kwargs):
    forms = "care(sys, Q, R[, S]) or care(A, B, Q[, R, S, E])"
    sys, rest, python_control = _split("care", args, 2, forms)
    if sys is not None:
        if E is not None:
            raise ControlArgument("care(sys, ...) takes the mass matrix from the system: E is for "
                                  "care(A, B, Q, R, S, E)")
        _at_most("care", rest, 3, forms)
        X, L, K = _care(sys, *rest, **kwargs)
        return (dense_solution(X, sys.n_v), L, K) if python_control else (X, L, K)
    _at_most("care", rest, 4, forms)
    if len(rest) == 4:
        if E is not None:
            raise ControlArgument("care() got E both positionally and as a keyword")
        rest, E = rest[:3], rest[3]
    A = _matrix("A", args[0])
    sys = _ode(A, args[1], M=None if E is None else _mass_matrix(E, A.shape[0]))
    X, L, K = _care(sys, *rest, **kwargs)
    return dense_solution(X, sys.n_v), L, K


def _mass_matrix(E, n: int):
    """python-control's ``E`` as the mass matrix: it must be symmetric positive definite here."""
    E = _matrix("E", E)
    if E.shape != (n, n):
        raise ControlDimension(f"E must have the shape of A ({n} x {n}), got {E.shape}")
    dense = E.toarray() if sp.issparse(E) else E
    spd = np.allclose(dense, dense.T, rtol=0, atol=1e-12 * max(abs(dense).max(), np.finfo(float).tiny))
    try:
        np.linalg.cholesky(dense)
    except np.linalg.LinAlgError:
        spd = False
    if not spd:
        raise ControlArgument("E must be symmetric positive definite: it is the mass matrix M of the descriptor "
                              "system (python-control's care also takes a general invertible E)")
    return E


@functools.wraps(_lqe)
def lqe(*args, **kwargs):
    forms = "lqe(sys, QN, RN[, NN]) or lqe(A, G, C, QN, RN[, NN])"
    sys, rest, python_control = _split("lqe", args, 3, forms)
    _at_most("lqe", rest, 3, forms)
    if sys is None:
        if "Bw" in kwargs:
            raise ControlArgument("lqe(A, G, C, ...) takes the noise input as G: Bw is for lqe(sys, ...)")
        A = _matrix("A", args[0])
        sys = _ode(A, np.zeros((A.shape[0], 1)), _matrix("C", args[2]))
        kwargs["Bw"] = _matrix("G", args[1])
    res = _lqe(sys, *rest, **kwargs)
    return _python_controls(res, sys.n_v) if python_control else res


def _taking_statespace(func):
    """``func`` whose system argument may be a python-control ``StateSpace`` (:func:`as_system`)."""
    @functools.wraps(func)
    def public(*args, **kwargs):
        if args:
            args = (as_system(args[0]), *args[1:])
        elif "sys" in kwargs:
            kwargs["sys"] = as_system(kwargs["sys"])
        return func(*args, **kwargs)

    return public


lyap = _taking_statespace(_lyap)
bernoulli = _taking_statespace(_bernoulli)
stabilize = _taking_statespace(_stabilize)
finite_eigs = _taking_statespace(_finite_eigs)
unstable_eigenpairs = _taking_statespace(_unstable_eigenpairs)
lqr_dense = _taking_statespace(_lqr_dense)
verify = _taking_statespace(_verify)
lqg = _taking_statespace(_lqg)
reduce_lqg = _taking_statespace(_reduce_lqg)
