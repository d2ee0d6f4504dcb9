"""python-control's objects and call forms, read into descriptorlqr's.

A function of the toolbox whose first argument is a system takes a
:class:`~descriptorlqr.system.DescriptorSystem` or a continuous-time python-control
``StateSpace`` (:func:`as_system`, applied by
:func:`~descriptorlqr.validation.checked_arguments`).  ``lqr``, ``care`` and ``lqe`` also take
python-control's matrix forms ``lqr(A, B, Q, R[, N])``, ``care(A, B, Q[, R, S, E])`` and
``lqe(A, G, C, QN, RN[, NN])`` (:func:`lqr_call`, :func:`care_call`, :func:`lqe_call`); given
matrices or a ``StateSpace``, they answer as python-control does, with the dense Riccati
solution ``X`` (:func:`dense_solution`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import ControlArgument, ControlDimension

__all__ = ["as_system", "is_system", "SystemCall", "lqr_call", "care_call", "lqe_call", "dense_solution",
           "one_of", "with_integrators"]


def _is_statespace(obj) -> bool:
    return all(hasattr(obj, name) for name in ("A", "B", "C", "D", "dt")) and not sp.issparse(obj)


def is_system(obj) -> bool:
    """Whether ``obj`` is a system (a ``DescriptorSystem`` or a python-control LTI object), not a matrix.

    Example
    -------
    >>> import numpy as np
    >>> from descriptorlqr.synthetic import random_ode
    >>> is_system(random_ode(4)), is_system(np.eye(4))
    (True, False)
    """
    from .system import DescriptorSystem

    return isinstance(obj, DescriptorSystem) or _is_statespace(obj) or _is_lti(obj)


def _is_lti(obj) -> bool:
    return all(hasattr(obj, name) for name in ("ninputs", "noutputs", "dt", "poles"))


def as_system(obj, name: str = "sys"):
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
        ``obj`` itself, or the ODE of the ``StateSpace`` (``M = I``, no pressure).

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
    from .system import DescriptorSystem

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


@dataclass(frozen=True)
class SystemCall:
    """What a call of ``lqr``, ``care`` or ``lqe`` gives, in either of python-control's forms.

    Attributes
    ----------
    sys : DescriptorSystem
        The system (built from the matrices in the matrix form).
    weights : tuple
        The weights given positionally after the system part, in the call's order.
    python_control : bool
        The system came as matrices or a python-control object: the answer is python-control's
        (a dense ``X``, see :func:`dense_solution`).
    """

    sys: object
    weights: tuple
    python_control: bool


def _matrix(name: str, value) -> np.ndarray:
    """A real 2-D array of a matrix argument (numbers become 1 × 1, as in python-control)."""
    if sp.issparse(value):
        return value
    try:
        out = np.array(value, dtype=float, ndmin=2)
    except (TypeError, ValueError) as exc:
        raise ControlArgument(f"{name} could not be converted to a real matrix: {exc}") from None
    if out.ndim != 2:
        raise ControlArgument(f"{name} must be a matrix (2-D), got {out.ndim} dimensions")
    return out


def _from_matrices(A, B, M=None, *, names=("A", "B")):
    from .system import DescriptorSystem

    A, B = _matrix(names[0], A), _matrix(names[1], B)
    rows = A.shape[0]
    return DescriptorSystem.from_arrays(A, B, np.zeros((1, rows)), M=M)


def _split(func: str, args: tuple, system_part: int, weights: int, forms: str):
    """The system and the positional weights of a call ``func(*args)``."""
    if not args:
        raise ControlArgument(f"{func}() needs a system: {forms}")
    if is_system(args[0]):
        sys, rest, python_control = as_system(args[0]), args[1:], not _is_descriptor(args[0])
    else:
        if not _matrix_like(args[0]):
            as_system(args[0])  # refuses it by name
        if len(args) < system_part:
            raise ControlArgument(f"{func}() was given {len(args)} positional argument(s) and no system: {forms}")
        sys, rest, python_control = None, args[system_part:], True
    if len(rest) > weights:
        raise ControlArgument(f"{func}() takes at most {weights} weight(s) after the system, got {len(rest)}: {forms}")
    return sys, tuple(rest) + (None,) * (weights - len(rest)), python_control


def _matrix_like(obj) -> bool:
    return sp.issparse(obj) or isinstance(obj, np.ndarray | list | tuple | int | float | np.number)


def _is_descriptor(obj) -> bool:
    from .system import DescriptorSystem

    return isinstance(obj, DescriptorSystem)


def lqr_call(args: tuple) -> SystemCall:
    """``lqr(sys[, Q, R, N])`` or ``lqr(A, B, Q, R[, N])``.

    Example
    -------
    >>> call = lqr_call(([[1.0]], [[1.0]], 1.0, 1.0))
    >>> call.sys.nstates, call.weights, call.python_control
    (1, (1.0, 1.0, None), True)
    """
    forms = "lqr(sys, Q, R[, N]) or lqr(A, B, Q, R[, N])"
    sys, weights, python_control = _split("lqr", args, 2, 3, forms)
    if sys is None:
        sys = _from_matrices(args[0], args[1])
    return SystemCall(sys, weights, python_control)


def care_call(args: tuple, E=None) -> SystemCall:
    """``care(sys[, Q, R])`` or python-control's ``care(A, B, Q[, R, S, E])``; ``E`` is the mass matrix.

    Example
    -------
    >>> call = care_call(([[1.0, 0.0], [0.0, -1.0]], [[1.0], [1.0]], [[1.0, 0.0], [0.0, 1.0]]))
    >>> call.sys.nstates, call.python_control
    (2, True)
    """
    forms = "care(sys, Q, R) or care(A, B, Q[, R, S, E])"
    sys, weights, python_control = _split("care", args, 2, 4, forms)
    if sys is not None:
        if weights[3] is not None or E is not None:
            raise ControlArgument("care(sys, ...) takes the mass matrix from the system: E is for "
                                  "care(A, B, Q, R, S, E)")
        return SystemCall(sys, weights[:3], python_control)
    if weights[3] is not None:
        if E is not None:
            raise ControlArgument("care() got E both positionally and as a keyword")
        E = weights[3]
    A = _matrix("A", args[0])
    return SystemCall(_from_matrices(A, args[1], None if E is None else _mass_matrix(E, A.shape[0])), weights[:3],
                      python_control)


def _mass_matrix(E, n: int) -> np.ndarray:
    """python-control's ``E`` as the mass matrix: it must be symmetric positive definite here."""
    E = _matrix("E", E)
    if E.shape != (n, n):
        raise ControlDimension(f"E must have the shape of A ({n} x {n}), got {E.shape}")
    dense = E.toarray() if sp.issparse(E) else E
    symmetric = dense.shape[0] == dense.shape[1] and np.allclose(dense, dense.T, rtol=0, atol=1e-12 * abs(dense).max())
    try:
        np.linalg.cholesky(dense)
    except np.linalg.LinAlgError:
        symmetric = False
    if not symmetric:
        raise ControlArgument("E must be symmetric positive definite: it is the mass matrix M of the descriptor "
                              "system (python-control's care also takes a general invertible E)")
    return E


def lqe_call(args: tuple) -> tuple[SystemCall, np.ndarray | None]:
    """``lqe(sys[, QN, RN, NN])`` or ``lqe(A, G, C, QN, RN[, NN])``, and the noise input ``G`` of the matrix form.

    Example
    -------
    >>> call, G = lqe_call(([[-1.0]], [[1.0]], [[1.0]], 1.0, 0.1))
    >>> call.weights, G.shape
    ((1.0, 0.1, None), (1, 1))
    """
    from .system import DescriptorSystem

    forms = "lqe(sys, QN, RN[, NN]) or lqe(A, G, C, QN, RN[, NN])"
    if args and not is_system(args[0]):
        if len(args) < 3:
            raise ControlArgument(f"lqe() was given {len(args)} positional argument(s) and no system: {forms}")
        A, G, C = _matrix("A", args[0]), _matrix("G", args[1]), _matrix("C", args[2])
        rest = args[3:]
        if len(rest) > 3:
            raise ControlArgument(f"lqe() takes at most 3 weights after A, G, C, got {len(rest)}: {forms}")
        sys = DescriptorSystem.from_arrays(A, np.zeros((A.shape[0], 1)), C)
        return SystemCall(sys, tuple(rest) + (None,) * (3 - len(rest)), True), G
    sys, weights, python_control = _split("lqe", args, 3, 3, forms)
    return SystemCall(sys, weights, python_control), None


def one_of(name: str, positional, keyword):
    """The argument ``name``, given either positionally or as a keyword (not both).

    Example
    -------
    >>> one_of("R", None, 2.0)
    2.0
    """
    if positional is not None and keyword is not None:
        raise ControlArgument(f"{name} was given both positionally and as a keyword")
    return keyword if positional is None else positional


def dense_solution(S, n: int) -> np.ndarray:
    """The dense ``X = Z Zᵀ`` of a low-rank factor (python-control's ``X``), or zeros without one.

    Example
    -------
    >>> from descriptorlqr.linalg.lowrank import LowRankFactor
    >>> dense_solution(LowRankFactor(np.ones((2, 1))), 2).tolist()
    [[1.0, 1.0], [1.0, 1.0]]
    """
    if S is None:
        raise ControlArgument("python-control's answer includes the dense X: factor=False keeps none")
    Z = S.Z
    return Z @ Z.T if Z.shape[1] else np.zeros((n, n))


def with_integrators(sys, integral_action):
    """The system with the integrators ``ξ' = C_i z`` of python-control's ``integral_action=C_i`` added to its state.

    ``M`` extends by the identity, ``A`` by the rows ``[C_i 0]``, ``B``, ``G`` and ``C`` by zeros:
    the state is ``(z, ξ)`` and a feedback has ``n_v + k`` columns, as in ``control.lqr``.

    Parameters
    ----------
    sys : DescriptorSystem
        The system (with a built-in operator).
    integral_action : array_like, (k, n_v)
        ``C_i``.

    Returns
    -------
    DescriptorSystem
        The augmented system.

    Raises
    ------
    ControlArgument
        If ``C_i`` has complex or non-finite entries, or the system has an operator of the user's
        (it cannot be extended).
    ControlDimension
        If ``C_i`` does not have ``n_v`` columns.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> with_integrators(random_ode(4, seed=0), np.eye(1, 4)).n_v
    5
    """
    from .system import DescriptorSystem
    from .validation import as_dense

    C_i = as_dense("integral_action", integral_action, sys.n_v, rows=False)
    if not sys.operator_is_builtin:
        raise ControlArgument("integral_action extends the system's matrices: this system has an operator of its "
                              "own, which cannot be extended (build the system with integrators yourself)")
    k = C_i.shape[0]
    M = sp.block_diag([sys.M, sp.identity(k)], format="csr")
    A = sp.bmat([[sys.A, sp.csr_matrix((sys.n_v, k))], [sp.csr_matrix(C_i), sp.csr_matrix((k, k))]], format="csr")
    G = sp.vstack([sys.G, sp.csr_matrix((k, sys.n_p))], format="csr")
    return DescriptorSystem(M, A, G, np.vstack([sys.B, np.zeros((k, sys.ninputs))]),
                            np.hstack([sys.C, np.zeros((sys.noutputs, k))]), D=sys.D, check_rank=False,
                            backend=sys.operator.backend, search_shifts=sys.search_shifts)
