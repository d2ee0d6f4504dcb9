"""One-off solves of the model builder and the time stepper are checked: a wrong solution is repaired or named."""

import numpy as np
import pytest
import scipy.sparse as sp

import descriptorlqr as dl
from descriptorlqr.linalg import backends


class _WrongFactor:
    """A factorisation whose solutions are off by a large amount and that says so, as a failed PARDISO solve does."""

    def __init__(self, matrix, backend="auto"):
        self.last_unrefined, self.last_residual = 0, 0.0

    def solve(self, rhs, refine_tol=None, transpose=False):
        self.last_unrefined, self.last_residual = np.atleast_2d(rhs.T).shape[0], 82.0
        return np.asarray(rhs) * 1e5


@pytest.fixture()
def saddle():
    rng = np.random.default_rng(0)
    n, m = 40, 8
    A = sp.random(n, n, density=0.2, random_state=1) + 5 * sp.eye(n)
    G = sp.csr_matrix(rng.standard_normal((n, m)))
    return sp.bmat([[A, G], [G.T, None]], format="csr"), rng.standard_normal((n + m, 2))


def test_a_wrong_solution_is_solved_again_with_superlu(monkeypatch, saddle, caplog):
    F, b = saddle
    real = backends.factorize
    monkeypatch.setattr(backends, "factorize", lambda m, backend="auto": real(m, "superlu") if backend == "superlu"
                        else _WrongFactor(m))
    x = backends.solve_once(F, b, "pardiso" if "pardiso" in backends.available_backends() else "auto",
                            what="a test system")
    assert np.linalg.norm(F @ x - b) <= 1e-12 * np.linalg.norm(b)
    if "pardiso" in backends.available_backends():
        assert "a test system" in caplog.text and "SuperLU" in caplog.text


def test_a_solve_that_superlu_cannot_repair_names_what_it_was(monkeypatch, saddle):
    F, b = saddle
    monkeypatch.setattr(backends, "factorize", lambda m, backend="auto": _WrongFactor(m))
    with pytest.raises(dl.SolverError, match="the lifting of a test: the"):
        backends.solve_once(F, b, "auto", what="the lifting of a test")


def test_require_refined_names_the_solve():
    fac = _WrongFactor(None)
    fac.solve(np.ones(3))
    with pytest.raises(dl.SolverError, match="a time step: 1 column"):
        backends.require_refined(fac, "a time step")


@pytest.mark.skipif("pardiso" not in backends.available_backends(), reason="the repair falls back from PARDISO")
def test_the_builder_repairs_wrong_pardiso_solves(monkeypatch):
    """The regression: a level-4 build once got B of norm 2e5 (0.025) from an unrepaired PARDISO solve."""
    good = dl.von_karman(level=0, Re=100.0, backend="pardiso")
    real = backends.factorize
    used = []

    def pardiso_wrong(m, backend="auto"):
        used.append(backends.resolve_backend(backend, m.shape[0]))
        return real(m, "superlu") if used[-1] == "superlu" else _WrongFactor(m)

    monkeypatch.setattr(backends, "factorize", pardiso_wrong)
    again = dl.von_karman(level=0, Re=100.0, backend="pardiso")
    assert again is not good and used.count("pardiso") >= 2 and "superlu" in used  # the Stokes start and the lifting
    assert np.linalg.norm(again.sys.B - good.sys.B) <= 1e-10 * np.linalg.norm(good.sys.B)


@pytest.mark.skipif("pardiso" not in backends.available_backends(), reason="MKL PARDISO not available")
def test_residual_products_split_over_the_cores_give_the_same_solves(monkeypatch):
    from descriptorlqr import synthetic
    from descriptorlqr.linalg import refine

    monkeypatch.setattr(refine, "thread_budget", lambda: 3)
    sys = synthetic.random_index2(400, 60, unstable=[0.3], seed=3).with_backend("pardiso")
    rhs = np.random.default_rng(3).standard_normal((sys.n_v, 5))
    plain = [sys.operator.solve(q, rhs) for q in (0.5, 0.5 + 2j)]
    plain_residual = sys.operator.factor("T", 0.5 + 2j).last_residual_block.copy()
    sys.operator.clear()
    monkeypatch.setattr(refine, "SPLIT_ROWS", 0)  # every residual product in three row blocks
    split = [sys.operator.solve(q, rhs) for q in (0.5, 0.5 + 2j)]
    fac = sys.operator.factor("T", 0.5 + 2j)
    assert isinstance(fac._row_blocks, refine.RowBlocks) and len(fac._row_blocks.blocks) == 3
    for a, b in zip(plain, split, strict=True):
        assert np.array_equal(a, b)  # the same sums, row by row
    assert np.array_equal(fac.last_residual_block, plain_residual)
