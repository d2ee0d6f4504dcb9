"""The residual of a Sherman–Morrison–Woodbury solve, derived from the residuals of its two solves.

With a refining backend (PARDISO) the first check of a feedback solve needs no product with the
closed-loop matrix: ``r + r_u s − Ū (W s − Vᵀ x)`` is its residual.  These tests compare it with the
product, check that it settles ordinary solves, and that a cancelling formula (the shift at
``−λ`` of an eigenvalue the feedback moves) is still caught.
"""

from __future__ import annotations

import numpy as np
import pytest

from descriptorlqr import synthetic
from descriptorlqr.linalg.backends import available_backends
from descriptorlqr.operators import feedback_update

pytestmark = pytest.mark.skipif("pardiso" not in available_backends(), reason="MKL PARDISO not available")


@pytest.fixture(scope="module")
def index2():
    return synthetic.random_index2(300, 40, unstable=[0.4, 0.2 + 1.0j], seed=5).with_backend("pardiso")


@pytest.mark.parametrize("q", [-0.7, -0.5 - 3.0j])
@pytest.mark.parametrize("transpose", [True, False])
def test_derived_residual_is_the_closed_loop_residual(index2, q, transpose):
    sad = index2.operator
    rng = np.random.default_rng(11)
    K = rng.standard_normal((index2.ninputs, index2.n_v)) * 0.1
    U, V = feedback_update(K, index2.B, transpose)
    form = "T" if transpose else "N"
    rhs = rng.standard_normal((index2.n_v, 3))
    key = sad.updates.key(form, q, U, V, None)
    both, r_both = sad.raw_solve(form, q, np.hstack([rhs, U]).astype(complex), full_solution=True,
                                 with_residual=True)
    assert r_both is not None  # PARDISO keeps the residual of its refinement
    sad.updates.store(key, U, V, both[:, 3:], r_both[:, 3:])
    x, (derived, spread) = sad.updates.correct(key, U, V, both[:, :3], r_both[:, :3])
    product = sad.matrices.closed_loop_residual(form, q, U, V, rhs.astype(complex), x)
    scale = np.linalg.norm(rhs, axis=0)
    # both are rounding-level residuals; they agree to rounding at the scale of the spread
    assert np.all(np.linalg.norm(derived - product, axis=0) <= 1e-13 * np.maximum(spread, 1.0) * 100 + 1e-15 * scale)
    assert np.all(spread < 1e3 * np.linalg.norm(x, axis=0))  # no cancellation at these shifts


def test_feedback_solves_are_settled_without_a_product(index2):
    sad = index2.operator
    rng = np.random.default_rng(12)
    K = rng.standard_normal((index2.ninputs, index2.n_v)) * 0.1
    rhs = rng.standard_normal((index2.n_v, 2))
    before = sad.stats.derived_residuals, sad.stats.derived_rejected
    x = sad.solve(-0.9 + 2.0j, rhs, update=feedback_update(K, index2.B, True))
    assert (sad.stats.derived_residuals - before[0], sad.stats.derived_rejected - before[1]) == (1, 0)
    A, M, G = (m.toarray() for m in (index2.A, index2.M, index2.G))
    B = index2.B
    F = A.T + (-0.9 + 2.0j) * M - K.T @ B.T
    saddle = np.block([[F, G], [G.T, np.zeros((G.shape[1], G.shape[1]))]])
    exact = np.linalg.solve(saddle, np.vstack([rhs, np.zeros((G.shape[1], 2))]))[: index2.n_v]
    assert np.linalg.norm(x - exact) <= 1e-10 * np.linalg.norm(exact)


def test_a_cancelling_formula_is_not_settled_by_the_derived_residual():
    """Toward ``q = −λ_u`` the formula cancels (``‖x‖ + ‖F_u s‖ ≫ ‖x + F_u s‖``): there the derived
    check is not trusted and the product decides; every accepted solve has a small true backward error."""
    sys = synthetic.random_ode(60, unstable=[0.6, 0.3 + 0.8j], seed=0).with_backend("pardiso")
    bern = sys.bernoulli()
    z = bern.eigenvalues[np.argmin(np.abs(bern.eigenvalues.imag))].real  # the real unstable eigenvalue
    rhs = sys.project_dual(sys.C.T)
    A, M = sys.A.toarray(), sys.M.toarray()
    rejected = []
    for gap in (1e-1, 1e-2, 1e-3):
        sad = sys.with_backend("pardiso").operator
        q = -z * (1 + gap)
        x = sad.solve(q, rhs, update=feedback_update(bern.K0, sys.B, True))
        rejected.append(sad.stats.derived_rejected)
        F = A.T + q * M - bern.K0.T @ sys.B.T
        backward = np.linalg.norm(F @ x - rhs, axis=0) / (np.linalg.norm(F, 1) * np.linalg.norm(x, axis=0)
                                                          + np.linalg.norm(rhs, axis=0))
        assert backward.max() <= 1e-12, gap
    assert rejected == [0, 0, 1]  # measured: accepted at 1e-1 and 1e-2, not at 1e-3 (and at 3e-3)


@pytest.mark.parametrize("dtype", [np.float64, np.complex128])
@pytest.mark.parametrize("order", ["C", "F", "view"])
def test_column_norms_match_numpy(dtype, order):
    from descriptorlqr.linalg.refine import column_norms

    rng = np.random.default_rng(13)
    X = rng.standard_normal((500, 6)) * np.logspace(-8, 8, 6)
    if dtype is np.complex128:
        X = X + 1j * rng.standard_normal((500, 6))
    X = np.asfortranarray(X) if order == "F" else (X[::2, ::2] if order == "view" else X)
    ref = np.linalg.norm(X, axis=0)
    assert np.allclose(column_norms(X), ref, rtol=1e-13, atol=0)
