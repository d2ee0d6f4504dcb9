"""Checks of user input shared by the system and the solvers: each error names the argument.

Matrices are copied to real arrays (complex entries with a non-zero imaginary part, non-finite
entries and wrong shapes are refused); scalars are checked for range.  Nothing here knows about
systems beyond their sizes.
"""

from __future__ import annotations

import functools
import inspect
import numbers

import numpy as np
import scipy.sparse as sp

from .errors import ControlArgument, ControlDimension

__all__ = ["as_sparse", "as_dense", "positive", "positive_integer", "flag", "complex_points", "feedback_matrix",
           "checked_arguments"]


def _real(name: str, out):
    """``out`` (an ndarray or sparse matrix) as real: a complex one with a non-zero imaginary part is refused."""
    if np.iscomplexobj(out):
        imag = out.imag
        if (imag.nnz if sp.issparse(imag) else np.count_nonzero(imag)):
            raise ControlArgument(f"{name} has complex entries: descriptor systems here are real")
        out = out.real
    return out


def as_sparse(name: str, mat) -> sp.csr_matrix:
    """A real CSR copy of ``mat`` (the caller's arrays are never shared or modified).

    Example
    -------
    >>> as_sparse("M", np.eye(2)).nnz
    2
    """
    if mat is None:
        raise ControlArgument(f"{name} is required")
    try:
        mat = mat if sp.issparse(mat) else np.asarray(mat)
    except (TypeError, ValueError) as exc:
        raise ControlArgument(f"{name} could not be converted to a real sparse matrix: {exc}") from None
    mat = _real(name, mat)
    try:
        out = sp.csr_matrix(mat, dtype=float, copy=True)
    except (TypeError, ValueError) as exc:
        raise ControlArgument(f"{name} could not be converted to a real sparse matrix: {exc}") from None
    if out.ndim != 2:
        raise ControlDimension(f"{name} must be two-dimensional, got shape {out.shape}")
    out.sum_duplicates()
    if not np.all(np.isfinite(out.data)):
        raise ControlArgument(f"{name} has non-finite entries (NaN or inf)")
    return out


def as_dense(name: str, mat, n: int, rows: bool) -> np.ndarray:
    """A real 2-D copy of ``mat``; a vector is one column (``rows``) or one row, with ``n`` entries.

    Example
    -------
    >>> as_dense("B", [1.0, 2.0], 2, rows=True).shape
    (2, 1)
    """
    if mat is None:
        raise ControlArgument(f"{name} is required")
    try:
        out = mat.toarray() if sp.issparse(mat) else np.asarray(mat)
    except (TypeError, ValueError) as exc:
        raise ControlArgument(f"{name} could not be converted to a real array: {exc}") from None
    out = _real(name, out)
    try:
        out = np.array(out, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ControlArgument(f"{name} could not be converted to a real array: {exc}") from None
    if out.ndim == 1:
        out = out[:, None] if rows else out[None, :]
    if out.ndim != 2:
        raise ControlDimension(f"{name} must be two-dimensional, got shape {out.shape}")
    if (out.shape[0] if rows else out.shape[1]) != n:
        which = "rows" if rows else "columns"
        raise ControlDimension(f"{name} must have {n} {which} (like M), got shape {out.shape}")
    if out.size == 0:
        what = "input (a column)" if rows else "output (a row)"
        raise ControlDimension(f"{name} must have at least one {what}, got shape {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ControlArgument(f"{name} has non-finite entries (NaN or inf)")
    return out


def positive(name: str, value, *, below_one: bool = False) -> float:
    """``value`` as a float if it is a positive finite real number (and below 1 with ``below_one``).

    Example
    -------
    >>> positive("tol", 1e-10, below_one=True)
    1e-10
    """
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real) or not np.isfinite(value) \
            or value <= 0 or (below_one and value >= 1):
        what = "a number in (0, 1)" if below_one else "a positive finite number"
        raise ControlArgument(f"{name} must be {what}, got {value!r}")
    return float(value)


def positive_integer(name: str, value, *, minimum: int = 1) -> int:
    """``value`` as an int if it is an integer (not a bool) of at least ``minimum``.

    Example
    -------
    >>> positive_integer("maxiter", 3)
    3
    """
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ControlArgument(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def flag(name: str, value, *, optional: bool = False) -> bool | None:
    """``value`` as a bool if it is one (``None`` too with ``optional``); strings such as ``'no'`` are refused.

    Example
    -------
    >>> flag("verbose", "no")
    Traceback (most recent call last):
    ...
    descriptorlqr.errors.ControlArgument: verbose must be True or False, got 'no'
    """
    if value is None and optional:
        return None
    if not isinstance(value, bool | np.bool_):
        raise ControlArgument(f"{name} must be {'None, ' if optional else ''}True or False, got {value!r}")
    return bool(value)


def complex_points(name: str, value) -> tuple[complex, ...]:
    """``value`` (a number or a sequence of them) as a tuple of finite complex numbers.

    Example
    -------
    >>> complex_points("search_shifts", [0.5, 2j])
    ((0.5+0j), 2j)
    """
    try:
        points = tuple(complex(s) for s in np.atleast_1d(np.asarray(value, dtype=complex)).ravel())
    except (TypeError, ValueError):
        raise ControlArgument(f"{name} must be complex numbers, got {value!r}") from None
    if not all(np.isfinite(s) for s in points):
        raise ControlArgument(f"{name} must be finite, got {points}")
    return points


def feedback_matrix(sys, K0, name: str = "K0") -> np.ndarray:
    """A real ``(n_r, n_v)`` copy of the feedback ``K0`` of ``sys``, checked.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> feedback_matrix(random_ode(5, seed=0), np.zeros((2, 5))).shape
    (2, 5)
    """
    try:
        K0 = np.asarray(K0)
    except (TypeError, ValueError) as exc:
        raise ControlArgument(f"{name} could not be converted to a real array: {exc}") from None
    if np.iscomplexobj(K0):
        raise ControlArgument(f"{name} has complex entries: feedbacks here are real")
    try:
        K0 = np.array(K0, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ControlArgument(f"{name} could not be converted to a real array: {exc}") from None
    if K0.shape != (sys.ninputs, sys.n_v):
        raise ControlDimension(f"{name} must have shape (n_r, n_v) = {(sys.ninputs, sys.n_v)}, got {K0.shape}")
    if not np.all(np.isfinite(K0)):
        raise ControlArgument(f"{name} has non-finite entries")
    return K0


def checked_arguments(func):
    """Decorator: a call with an unknown, missing or surplus argument raises ``ControlArgument`` naming it.

    Python's own ``TypeError`` for such a call names the argument too, but is not the toolbox's
    error class, so ``except ControlArgument`` would miss it; the message also lists the
    arguments the function takes.

    Example
    -------
    >>> @checked_arguments
    ... def solve(sys, *, tol=1e-10):
    ...     return tol
    >>> solve(None, tolerance=1e-8)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    descriptorlqr.errors.ControlArgument: solve(): got an unexpected keyword argument 'tolerance' (it takes sys; ...)
    """
    signature = inspect.signature(func)
    kinds = inspect.Parameter
    positional = [n for n, p in signature.parameters.items() if n != "self"
                  and p.kind in (kinds.POSITIONAL_ONLY, kinds.POSITIONAL_OR_KEYWORD)]
    keywords = [n for n, p in signature.parameters.items() if p.kind is kinds.KEYWORD_ONLY]
    takes = "it takes " + ", ".join(positional) + (f"; keyword-only: {', '.join(keywords)}" if keywords else "")

    @functools.wraps(func)
    def checked(*args, **kwargs):
        try:
            signature.bind(*args, **kwargs)
        except TypeError as exc:
            raise ControlArgument(f"{func.__qualname__}(): {exc} ({takes})") from None
        return func(*args, **kwargs)

    return checked
