"""The operator interface: its two implementations against dense algebra, and a third plugged in from outside."""

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp

import descriptorlqr as dl
from descriptorlqr import synthetic
from descriptorlqr.linalg.assembly import ShiftedSaddle
from descriptorlqr.linalg.backends import available_backends
from descriptorlqr.linalg.ode import ODEOperator
from descriptorlqr.linalg.saddle import SaddlePointSolver
from descriptorlqr.operators import FactorCost, Operator, feedback_update


@pytest.fixture(scope="module")
def systems():
    return {"ode": synthetic.random_ode(30, unstable=[0.4, 0.2 + 1j], mass="spd", seed=3),
            "index2": synthetic.random_index2(60, 9, unstable=[0.3], seed=4)}


def _dense_solve(sys, q, rhs, transpose, update):
    """The velocity part of the (updated) shifted saddle-point system, densely."""
    M, A, G = sys.M.toarray(), sys.A.toarray(), sys.G.toarray()
    top = (A.T if transpose else A) + q * M
    if update is not None:
        top = top - update[0] @ update[1].T
    n, p = G.shape
    F = np.block([[top, G], [G.T, np.zeros((p, p))]])
    full = np.zeros((n + p, rhs.shape[1]), dtype=complex)
    full[:n] = rhs
    return np.linalg.solve(F, full)[:n]


def test_each_system_gets_the_operator_of_its_kind(systems):
    assert type(systems["ode"].operator) is ODEOperator
    assert type(systems["index2"].operator) is SaddlePointSolver
    assert not isinstance(systems["ode"].operator, SaddlePointSolver)  # siblings: the ODE has no saddle matrices
    assert all(isinstance(s.operator, Operator) for s in systems.values())


@pytest.mark.parametrize("kind", ["ode", "index2"])
@pytest.mark.parametrize("transpose", [True, False])
@pytest.mark.parametrize("q", [-0.7, -0.3 + 2.0j])
def test_shifted_solves_with_and_without_a_feedback_match_dense_algebra(systems, kind, transpose, q):
    sys = systems[kind]
    rng = np.random.default_rng(0)
    rhs = rng.standard_normal((sys.n_v, 3))
    K = rng.standard_normal((sys.ninputs, sys.n_v))
    for update in (None, feedback_update(K, sys.B, transpose)):
        x = sys.operator.solve(q, rhs, transpose=transpose, update=update)
        ref = _dense_solve(sys, q, rhs, transpose, update)
        assert np.linalg.norm(x - ref) <= 1e-10 * np.linalg.norm(ref)
        assert np.linalg.norm(sys.G.T @ x) <= 1e-12 * np.linalg.norm(x)


@pytest.mark.parametrize("backend", ["superlu", "pardiso"])
def test_a_solve_without_columns_is_empty(systems, backend):
    """A factor of rank 0 (a Newton run that accepted no step) is certified with solves of no columns."""
    op = systems["index2"].with_backend(backend).operator
    assert op.solve(0.5 + 1j, np.zeros((op.n, 0))).shape == (op.n, 0)
    assert op.solve_mass(np.zeros((op.n, 0))).shape == (op.n, 0)


@pytest.mark.parametrize("kind", ["ode", "index2"])
def test_projections_and_mass_solves(systems, kind):
    sys = systems[kind]
    op = sys.operator
    rng = np.random.default_rng(1)
    v, f = rng.standard_normal((sys.n_v, 2)), rng.standard_normal((sys.n_v, 2))
    Minv = np.linalg.inv(sys.M.toarray())
    Pv = op.project_velocity(v)
    assert np.linalg.norm(sys.G.T @ Pv) <= 1e-12 * np.linalg.norm(v)
    assert np.allclose(op.project_velocity(Pv), Pv, rtol=0, atol=1e-12 * np.linalg.norm(v))  # a projection
    assert np.linalg.norm(sys.G.T @ (Minv @ op.project_dual(f))) <= 1e-12 * np.linalg.norm(f)
    T = sys.projected().T
    assert np.allclose(op.solve_mass(f), T @ (T.T @ f), rtol=0, atol=1e-12 * np.linalg.norm(f))
    assert np.allclose(op.solve_plain_mass(f), Minv @ f, rtol=0, atol=1e-12 * np.linalg.norm(Minv @ f))
    assert np.allclose(op.apply_A(v, transpose=True), sys.A.T @ v) and np.allclose(op.apply_M(v), sys.M @ v)
    if kind == "ode":
        assert np.array_equal(Pv, v) and Pv is not v


def test_factor_cost_release_and_a_backend_copy(systems):
    sys = synthetic.random_index2(60, 9, unstable=[0.3], seed=4)
    cost = sys.operator.factor_cost()
    assert isinstance(cost, FactorCost) and cost.budget_bytes == sys.operator.memory_budget
    assert cost.factor_bytes > 8 * sys.n_v  # at least the values of a triangular factor
    misses = sys.operator.stats.misses
    sys.operator.solve(0.0, np.ones(sys.n_v))
    assert sys.operator.stats.misses == misses  # the cost query made the q = 0 factorisation
    sys.operator.release(0.0)
    assert sys.operator.factor_cost().factor_bytes == cost.factor_bytes  # measured once, not factorised again
    assert sys.operator.stats.misses == misses
    sys.operator.solve(0.0, np.ones(sys.n_v))
    assert sys.operator.stats.misses == misses + 1
    before = sys.operator
    copy = sys.with_backend("superlu")
    assert sys.operator is before and copy.operator is not before and copy.operator.backend == "superlu"
    assert copy.M is sys.M  # the validated matrices are shared, not copied again
    copy.operator.clear()  # frees the copy's factorisations only (they are not shared)
    assert np.allclose(sys.operator.solve_plain_mass(sys.M @ np.ones(sys.n_v)), 1.0)
    K1 = sys.lqr(lam=1.0, method="radi", backend="superlu").K
    assert sys.operator is before  # lqr(backend=...) leaves the caller's system alone
    assert np.linalg.norm(K1 - sys.lqr(lam=1.0, method="radi").K) <= 1e-10 * np.linalg.norm(K1)


@pytest.mark.skipif("pardiso" not in available_backends(), reason="MKL PARDISO not available")
@pytest.mark.parametrize("kind", ["real", "complex"])
def test_pardiso_counts_the_operations_of_its_factorisations(kind):
    """On a dense pattern the counts are those of dense LU: 2n³/3 flops, n² factor entries (×4 complex)."""
    from descriptorlqr.linalg.pardiso import PardisoFactor

    n, rng = 600, np.random.default_rng(0)
    A = rng.standard_normal((n, n)) + n * np.eye(n) + (1j * rng.standard_normal((n, n)) if kind == "complex" else 0)
    fac = PardisoFactor.of(sp.csr_matrix(A))
    unit = 4 if kind == "complex" else 1  # a complex multiply-add is four real ones
    assert fac.flops == pytest.approx(unit * 2 * n**3 / 3, rel=0.02)  # counted in whole millions: 143e6 of 144e6
    assert fac.substitution_flops == pytest.approx(unit * 2 * n**2, rel=1e-3)
    sys = synthetic.random_index2(300, 40, unstable=[0.3], seed=1)
    cost = sys.with_backend("pardiso").operator.factor_cost()
    assert cost.factor_flops >= 1e7 and cost.substitution_flops > 0  # the saddle matrices' counts reach the cost
    assert sys.with_backend("superlu").operator.factor_cost().factor_flops is None  # SuperLU does not count


def test_the_default_cache_budget_follows_the_machines_memory_not_what_is_free(monkeypatch):
    """A quarter of the machine's memory, at most 6 GiB; a third of the free memory only where little is free."""
    from descriptorlqr.linalg import memory as memory_module

    GiB = 2**30
    memory = {"MemTotal": 16 * GiB}
    monkeypatch.setattr(memory_module, "_meminfo", lambda field: memory[field])
    budgets = []
    for free in (15.8, 14.1, 12.0):  # other processes take and free memory: the budget stays
        memory["MemAvailable"] = int(free * GiB)
        budgets.append(memory_module.default_memory_budget())
    assert budgets == [4 * GiB] * 3
    memory["MemAvailable"] = 6 * GiB  # little is free: a third of it
    assert memory_module.default_memory_budget() == 2 * GiB
    memory.update(MemTotal=64 * GiB, MemAvailable=60 * GiB)
    assert memory_module.default_memory_budget() == 6 * GiB


class DenseOperator:
    """A third operator, written outside the package: dense saddle-point solves, no caching, no SMW."""

    backend = "dense-test"
    memory_budget = 2**30
    refine_tol = 1e-12

    def __init__(self, sys):
        self.M, self.A, self.G = (m.toarray() for m in (sys.M, sys.A, sys.G))
        self.n = sys.n_v
        self.solves = 0
        self.stats = SimpleNamespace(as_dict=lambda: {"solves": self.solves})

    def _saddle(self, top, rhs):
        n, p = self.G.shape
        rhs = np.asarray(rhs)
        full = np.zeros((n + p,) + rhs.shape[1:], dtype=np.result_type(top, rhs))
        full[:n] = rhs
        self.solves += 1
        return np.linalg.solve(np.block([[top, self.G], [self.G.T, np.zeros((p, p))]]), full)[:n]

    def apply_A(self, V, *, transpose=False):
        return (self.A.T if transpose else self.A) @ V

    def apply_M(self, V):
        return self.M @ V

    def solve(self, q, rhs, *, transpose=True, update=None, refine_tol=None):
        top = (self.A.T if transpose else self.A) + q * self.M
        return self._saddle(top if update is None else top - update[0] @ update[1].T, rhs)

    def solve_mass(self, rhs):
        return self._saddle(self.M, rhs)

    def solve_plain_mass(self, rhs):
        return np.linalg.solve(self.M, rhs)

    def project_velocity(self, v):
        return self.solve_mass(self.M @ v)

    def project_dual(self, f):
        return self.M @ self.solve_mass(f)

    def factor_cost(self):
        return FactorCost(self.M.nbytes, 0, self.memory_budget)

    def release(self, q, *, transpose=True):
        pass

    def prefer(self, shifts, *, transpose=True):
        pass

    def clear(self):
        pass

    def anchor_shift(self, dtype):
        return -1.0


def test_preferred_factorisations_are_evicted_last():
    sys = synthetic.random_index2(60, 9, unstable=[0.3], seed=4)
    op = sys.operator
    cost = op.factor_cost()  # the factorisation at 0
    op.solve_mass(np.ones(sys.n_v))
    op.memory_budget = int(cost.shared_bytes + 2.6 * cost.factor_bytes)  # two shifts and the mass matrix's
    for q in (1.0, 2.0):
        op.solve(q, np.ones(sys.n_v))
    op.prefer([1.0])  # LRU alone would evict the mass matrix's and 1 for the next
    misses = op.stats.misses
    op.solve(3.0, np.ones(sys.n_v))
    op.solve(1.0, np.ones(sys.n_v))
    op.solve_mass(np.ones(sys.n_v))
    assert op.stats.misses == misses + 1  # only 2 went


def _with_dense_operator(sys):
    """``sys`` rebuilt from its matrices with the dense test operator, given to the constructor."""
    return dl.DescriptorSystem(sys.M, sys.A, sys.G, sys.B, sys.C, operator=DenseOperator)


@pytest.mark.parametrize("method", ["radi", "newton-adi"])
def test_a_third_operator_plugs_in_without_changing_the_solvers(method):
    reference = synthetic.random_index2(60, 9, unstable=[0.3, 0.1 + 1j], seed=5)
    sys = _with_dense_operator(reference)
    assert isinstance(sys.operator, DenseOperator) and isinstance(sys.operator, Operator)
    res = dl.lqr(sys, lam=1.0, method=method)
    ref = dl.lqr(reference, lam=1.0, method=method)
    assert res.history.converged and res.history.certified_residual <= 1e-10 and sys.operator.solves > 0
    assert np.linalg.norm(res.K - ref.K) <= 1e-9 * np.linalg.norm(ref.K)
    assert res.history.solver == {"solves": sys.operator.solves}


def test_the_dual_of_a_system_with_its_own_operator_solves_through_it():
    """``lqe`` solves the dual system, whose solves are the non-transposed ones of the given operator."""
    reference = synthetic.random_index2(60, 9, unstable=[0.3], seed=6)
    sys = _with_dense_operator(reference)
    L, _, E = dl.lqe(sys, rv=0.1, method="radi")
    L_ref = dl.lqe(reference, rv=0.1, method="radi").K
    assert sys.operator.solves > 0 and E.real.max() < 0
    assert np.linalg.norm(L - L_ref) <= 1e-9 * np.linalg.norm(L_ref)


def test_an_operator_is_given_by_the_constructor_or_a_copy_and_checked_against_the_matrices():
    sys = synthetic.random_index2(40, 6, unstable=[0.3], seed=7)
    other = sys.with_operator(DenseOperator(sys))
    assert isinstance(other.operator, DenseOperator) and type(sys.operator) is SaddlePointSolver
    with pytest.raises(AttributeError):
        sys.operator = DenseOperator(sys)  # not by overwriting an attribute

    wrong = DenseOperator(sys)
    wrong.A = 2.0 * wrong.A  # an operator with its own A would be inconsistent with the system
    with pytest.raises(dl.ControlArgument, match="apply_A does not multiply by this system's matrix"):
        sys.with_operator(wrong)
    with pytest.raises(dl.ControlArgument, match="must implement descriptorlqr.operators.Operator"):
        sys.with_operator(object())
    with pytest.raises(dl.ControlArgument, match="backend and memory_budget"):
        dl.DescriptorSystem(sys.M, sys.A, sys.G, sys.B, sys.C, operator=DenseOperator, backend="superlu")
    small = synthetic.random_index2(30, 5, seed=1)
    with pytest.raises(dl.ControlDimension, match="operator.n must be n_v"):
        sys.with_operator(DenseOperator(small))


def test_the_shifted_saddle_pattern_holds_duplicates_explicit_zeros_and_cancelling_entries():
    # base: a duplicate entry (summed), an explicit zero and an entry that q·M cancels at q = 1
    base = sp.coo_matrix(([1.0, 2.0, 0.0, -3.0, 4.0], ([0, 0, 1, 2, 2], [0, 0, 1, 2, 0])), shape=(3, 3))
    M = sp.coo_matrix(([3.0, 1.0, 3.0], ([2, 1, 0], [2, 1, 0])), shape=(3, 3))
    G = sp.csr_matrix(np.array([[1.0], [0.0], [2.0]]))
    saddle = ShiftedSaddle(base.tocsr(), M.tocsr(), G)
    assert saddle.pattern.nnz == 4 + 2 + 2  # the three diagonals and (2, 0); G and Gᵀ
    for q in (1.0, -0.5 + 2j):
        dense = np.block([[base.toarray() + q * M.toarray(), G.toarray()], [G.T.toarray(), np.zeros((1, 1))]])
        matrix = saddle.matrix(q)
        assert matrix.nnz == saddle.pattern.nnz  # the entry q·M cancels stays stored
        np.testing.assert_array_equal(matrix.toarray(), dense)
