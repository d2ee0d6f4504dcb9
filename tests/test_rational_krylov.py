"""The multi-shift rational Krylov search against dense eigenvalues of the projected model."""

import numpy as np
import pytest

from descriptorlqr import rational_krylov, spectrum, synthetic
from descriptorlqr.errors import ControlArgument
from descriptorlqr.operators import feedback_update
from descriptorlqr.rational_krylov import rational_search


def _dense(sys, K=None):
    p = sys.projected()
    return np.linalg.eigvals(p.A if K is None else p.A - p.B @ (K @ p.T))


def _check_nearest(sys, search, shifts, k, K=None, transpose=False):
    """Each settled shift holds the ``k`` dense eigenvalues nearest it, with eigenvectors in ``ker Gᵀ``."""
    ev = _dense(sys, K)
    F = sys.A.toarray() - (0 if K is None else sys.B @ K)
    F = F.T if transpose else F
    for s, f in zip(shifts, search.found, strict=True):
        sigma, lam, V = f
        assert sigma == s
        nearest = ev[np.argsort(np.abs(ev - s))[:k]]
        assert np.max(np.abs(np.sort(np.abs(lam - s)) - np.sort(np.abs(nearest - s)))) < 1e-8
        assert max(np.min(np.abs(ev - z)) for z in lam) < 1e-8
        for i in range(lam.size):
            x = V[:, i]
            residual = sys.operator.solve_mass(F @ x - lam[i] * (sys.M @ x))  # in ker Gᵀ coordinates
            assert np.sqrt(abs(residual.conj() @ (sys.M @ residual))) < 1e-7 * max(1.0, abs(lam[i]))
            if sys.n_p:
                assert np.linalg.norm(sys.G.T @ x) < 1e-10


def _counting_solves(sys):
    count = [0]
    solve = sys.operator.solve

    def counted(*args, **kwargs):
        count[0] += 1
        return solve(*args, **kwargs)

    sys.operator.solve = counted
    return count


@pytest.mark.parametrize("mass", ["identity", "spd"])
def test_nearest_eigenvalues_of_every_shift_for_fewer_solves_than_arpack(mass):
    """Shifts whose discs overlap (as a flow's do): one space serves them all."""
    sys = synthetic.random_ode(300, unstable=[0.4, 0.1 + 2j, 0.3 + 1j], mass=mass, seed=1)
    shifts = [0.0, 0.5 + 1j, 0.3 + 2.5j]
    count = _counting_solves(sys)
    search = rational_search(sys, shifts, k=8)
    assert search.unsettled == [] and count[0] == search.solves
    count[0] = 0
    for s in shifts:
        spectrum.finite_eigs(sys, k=8, sigma=s, tol=1e-8)
    print(f"{mass}: dimension {search.dimension}, {search.solves} solves; ARPACK {count[0]}")  # 72 and 256
    assert search.solves < count[0] / 2
    _check_nearest(sys, search, shifts, 8)


def test_without_recheck_the_pairs_are_those_of_when_each_pole_settled(monkeypatch):
    """``recheck=False`` (the first search for K0) returns each pole's pairs as they settled: the
    same nearest eigenvalues and eigenpairs, with fewer dense harmonic-Ritz eigenproblems."""
    sys = synthetic.random_ode(300, unstable=[0.4, 0.1 + 2j, 0.3 + 1j], seed=1)
    shifts = [0.0, 0.5 + 1j, 0.3 + 2.5j]
    calls = []
    harmonic = rational_krylov._Space.harmonic_ritz

    def counted(space, s, tol):
        calls.append((space.p, space.q) != space._pairs.get(s, (None,))[0])
        return harmonic(space, s, tol)

    monkeypatch.setattr(rational_krylov._Space, "harmonic_ritz", counted)
    eigenproblems = {}
    for recheck in (True, False):
        calls.clear()
        search = rational_search(sys, shifts, k=8, rightmost=6, recheck=recheck)
        eigenproblems[recheck] = sum(calls)
        assert search.unsettled == []
        _check_nearest(sys, search, shifts, 8)
    print(f"harmonic-Ritz eigenproblems: {eigenproblems}")
    assert eigenproblems[False] < eigenproblems[True]


def test_index2_system_and_closed_loop_transposed():
    sys = synthetic.random_index2(260, 40, unstable=[0.5, 0.2 + 1.5j], seed=3)
    K = np.random.default_rng(0).standard_normal((sys.ninputs, sys.n_v)) * 0.1
    shifts = [0.0, 0.3 + 1.0j]
    search = rational_search(sys, shifts, k=6, K=K, transpose=True)
    assert search.unsettled == []
    _check_nearest(sys, search, shifts, 6, K=K, transpose=True)


def test_widening_finds_every_unstable_eigenvalue_near_the_shift():
    unstable = list(np.linspace(0.1, 1.2, 10))
    sys = synthetic.random_ode(200, unstable=unstable, seed=4)
    search = rational_search(sys, [0.65], k=4, widen=True)  # amid the unstable ones
    sigma, lam, _ = search.found[0]
    assert lam.size == 16 and lam[np.argmax(np.abs(lam - 0.65))].real <= 0  # 4 → 8 → 16: the farthest is stable
    assert max(np.min(np.abs(lam - z)) for z in unstable) < 1e-8


def test_a_pole_on_an_eigenvalue_is_moved():
    sys = synthetic.far_diagonal_ode(200)  # diagonal: the shifted matrix is exactly singular there
    on = -np.linspace(0.3, 4.0, 199)[50]
    search = rational_search(sys, [on], k=5)
    sigma, lam, _ = search.found[0]
    assert sigma != on and abs(sigma - on) < 1e-2
    assert np.min(np.abs(lam - on)) < 1e-10  # the eigenvalue at the old pole is found
    _check_nearest(sys, search, [sigma], 5)


def test_small_system_spans_its_whole_state_space():
    """Dimension reaches the state count: the space is invariant and every eigenvalue exact."""
    sys = synthetic.random_ode(30, unstable=[0.3, 0.2 + 1j], seed=0)
    search = rational_search(sys, [0.0, 0.5 + 1j, 2.0], k=12)
    assert search.dimension == 30 and search.unsettled == []
    _check_nearest(sys, search, [0.0, 0.5 + 1j, 2.0], 12)


def test_unsettled_shifts_fall_back_to_arpack(monkeypatch):
    sys = synthetic.random_ode(300, unstable=[0.4, 0.1 + 2j], seed=1)
    monkeypatch.setattr(rational_krylov, "MAX_DIMENSION", 12)
    assert rational_search(sys, [0.0, 0.5 + 2j], k=8).unsettled == [0, 1]
    found = spectrum._searches(sys, [0.0, 0.5 + 2j], 8, 1e-8)
    ev = _dense(sys)
    for s, lam, _ in found:
        nearest = ev[np.argsort(np.abs(ev - s))[:8]]
        assert np.max(np.abs(np.sort(np.abs(lam - s)) - np.sort(np.abs(nearest - s)))) < 1e-8


def test_decomposition_holds_with_real_complex_and_infinite_poles():
    """``F V H̲ = M V K̲`` with ``V`` M-orthonormal, for every kind of step, with a feedback."""
    sys = synthetic.random_index2(200, 30, unstable=[0.5], seed=5)
    K = np.random.default_rng(1).standard_normal((sys.ninputs, sys.n_v)) * 0.1
    space = rational_krylov._Space(sys, 60, seed=0)
    update = feedback_update(K, sys.B, False)
    for step in range(24):
        space.extend([0.0, 0.4 + 1.5j, rational_krylov.INFINITE][step % 3], update, False, 1e-12)
    p, q = space.p, space.q
    V, H, Kb = space.V[:p].T, space.H[:p, :q], space.K[:p, :q]
    F = sys.A.toarray() - sys.B @ K
    relation = sys.operator.solve_mass(F @ V @ H - sys.M @ V @ Kb)  # its part in ker Gᵀ
    assert p == q + 1 == 33 and space.infinite_steps == 8
    assert np.linalg.norm(relation) < 1e-10 * np.linalg.norm(V @ Kb)
    assert np.linalg.norm(V.T @ sys.M @ V - np.eye(p)) < 1e-12


def test_closed_loop_check_sees_a_far_unstable_eigenvalue(monkeypatch):
    """+30 is far from every shift: the infinite pole of the closed-loop search finds it."""
    monkeypatch.setattr(spectrum, "DENSE_EIG_MAX_STATES", 0)
    sys = synthetic.far_diagonal_ode(300)
    spec = spectrum.closed_loop_spectrum(sys, np.zeros((sys.ninputs, sys.n_v)), shifts=[-0.5 + 0.5j])
    assert spec.unstable.size == 1 and abs(spec.unstable[0] - 30.0) < 1e-8
    assert spec.eigenvalues[0] == spec.unstable[0]


def test_pairs_from_inexact_solves_are_not_returned(caplog):
    """The decomposition's residuals trust the solves; the recomputed ones do not."""
    sys = synthetic.random_ode(200, unstable=[0.4, 0.1 + 2j], seed=1)
    solve, rng = sys.operator.solve, np.random.default_rng(0)

    def inexact(*args, **kwargs):  # a relative error of 1e-4 in every solve
        x = solve(*args, **kwargs)
        return x + 1e-4 * np.linalg.norm(x) * rng.standard_normal(x.shape) / np.sqrt(x.size)

    sys.operator.solve = inexact
    search = rational_search(sys, [0.0, 0.5 + 2j], k=6, rightmost=4)
    assert search.unsettled == [0, 1] and search.rightmost is None
    assert caplog.text.count("fails the recomputed residual") == 3  # settled by the decomposition, then refused


def test_an_unknown_verify_is_named():
    with pytest.raises(ControlArgument, match="verify must be 'all' or 'unstable', got 'some'"):
        rational_search(synthetic.random_ode(30, seed=0), [0.0], k=4, verify="some")


def test_poles_that_do_not_fit_the_cache_are_left_to_arpack():
    """Cycling through more factorisations than the cache holds would refactorise on every step."""
    sys = synthetic.random_ode(300, unstable=[0.4, 0.1 + 2j], seed=1)
    cost = sys.operator.factor_cost()
    # room for the mass matrix and one real pole, not for a complex one besides
    sys.operator.memory_budget = int((2.5 * cost.factor_bytes + 2 * cost.shared_bytes) / rational_krylov.CACHE_SHARE)
    assert rational_search(sys, [0.0], k=6).unsettled == []
    search = rational_search(sys, [0.0, 0.5 + 2j], k=6, rightmost=4)
    assert search.unsettled == [0, 1] and search.dimension == 0 and search.rightmost is None
    assert rational_krylov.pole_groups(sys, [0.0, 0.5 + 2j]) == [[0], [1]]
    near, _, _ = spectrum._searches(sys, [0.0, 0.5 + 2j], 6, 1e-8, rightmost=4)  # a space at 0, ARPACK at 0.5 + 2i
    ev = _dense(sys)
    for s, lam, _ in near:
        nearest = ev[np.argsort(np.abs(ev - s))[:6]]
        assert np.max(np.abs(np.sort(np.abs(lam - s)) - np.sort(np.abs(nearest - s)))) < 1e-8


def test_shifts_that_do_not_fit_together_are_searched_in_groups_that_do(monkeypatch):
    """Level 6 held three of K0's four shifts: two spaces instead of ARPACK at every shift."""
    sys = synthetic.random_ode(300, unstable=[0.4, 0.1 + 2j], seed=1)
    cost = sys.operator.factor_cost()
    # room for the mass matrix and three real units: 0 and 0.5 together, each complex pole alone
    sys.operator.memory_budget = int((4.5 * cost.factor_bytes + 2 * cost.shared_bytes) / rational_krylov.CACHE_SHARE)
    shifts = [0.0, 0.5, 0.5 + 2j, 0.5 + 4j]
    assert rational_krylov.pole_groups(sys, shifts) == [[0, 1], [2], [3]]

    def no_arpack(*args, **kwargs):
        raise AssertionError("ARPACK searched a shift")

    monkeypatch.setattr(spectrum, "finite_eigs", no_arpack)
    monkeypatch.setattr(spectrum, "rightmost_search", no_arpack)
    near, (far, _), _ = spectrum._searches(sys, shifts, 6, 1e-8, rightmost=4)
    ev = _dense(sys)
    assert [s for s, _, _ in near] == shifts
    for s, lam, _ in near:
        nearest = ev[np.argsort(np.abs(ev - s))[:6]]
        assert np.max(np.abs(np.sort(np.abs(lam - s)) - np.sort(np.abs(nearest - s)))) < 1e-8
    unstable = ev[ev.real > 0]  # as sets: sort_complex orders a conjugate pair by its rounding
    assert far.size == unstable.size and np.abs(far[:, None] - unstable[None, :]).min(axis=0).max() < 1e-8



def test_the_groups_take_turns_in_one_space():
    """What the first group's poles built serves the later shifts: fewer solves than a space per group."""
    sys = synthetic.random_ode(300, unstable=[0.4, 0.1 + 2j], seed=1)
    cost = sys.operator.factor_cost()
    sys.operator.memory_budget = int((4.5 * cost.factor_bytes + 2 * cost.shared_bytes) / rational_krylov.CACHE_SHARE)
    shifts = [0.0, 0.5, 0.5 + 2j, 0.5 + 4j]
    groups = rational_krylov.pole_groups(sys, shifts)
    joint = rational_search(sys, shifts, k=6, groups=groups)
    apart = [rational_search(sys, [shifts[i] for i in g], k=6) for g in groups]
    assert joint.unsettled == [] and all(a.unsettled == [] for a in apart)
    assert joint.solves < 0.75 * sum(a.solves for a in apart)  # measured 91 against 54 + 49 + 41
    joint = rational_search(sys, shifts, k=6, groups=groups)
    misses = sys.operator.stats.misses
    sys.operator.solve(0.0, np.ones(sys.n_v))  # the origin's factorisation outlived its group
    assert sys.operator.stats.misses == misses
    ev = _dense(sys)
    for s, lam, _ in joint.found:
        nearest = ev[np.argsort(np.abs(ev - s))[:6]]
        assert np.max(np.abs(np.sort(np.abs(lam - s)) - np.sort(np.abs(nearest - s)))) < 1e-8

def test_closed_loop_rounds_without_room_run_only_the_rightmost_search(monkeypatch):
    """As before the rational space: no ARPACK search at the shifts of the closed loop with K0."""
    sys = synthetic.far_diagonal_ode(300)
    cost = sys.operator.factor_cost()
    sys.operator.memory_budget = int(1.5 * cost.factor_bytes / rational_krylov.CACHE_SHARE)  # the mass matrix only

    def no_arpack(*args, **kwargs):
        raise AssertionError("ARPACK searched a shift")

    monkeypatch.setattr(spectrum, "finite_eigs", no_arpack)
    lam = spectrum.closed_loop_unstable(sys, np.zeros((sys.ninputs, sys.n_v)), search_shifts=[-1 + 1j])
    assert lam.size == 1 and abs(lam[0] - 30.0) < 1e-8  # ARPACK's rightmost search found it
