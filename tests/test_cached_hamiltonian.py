"""RADI's default shifts: Hamiltonian proposals snapped to the factorisations already made."""

import numpy as np
import pytest

from descriptorlqr.equations.cached_shifts import FLOP_TIME_SCALE, WIDE_SNAP_FROM, CachedHamiltonian
from descriptorlqr.equations.dense import lqr_dense
from descriptorlqr.linalg.backends import available_backends
from descriptorlqr.operators import FactorCost
from descriptorlqr.synthetic import oseen_square, random_index2


def _run(sys, shifts):
    res = sys.lqr(lam=1.0, method="radi", shifts=shifts, tol=1e-10, progress=False)
    return res, res.history


@pytest.mark.parametrize("make", [lambda: oseen_square(2), lambda: random_index2(300, 40, unstable=[0.3, 0.2 + 2j],
                                                                                    seed=1)])
def test_cached_hamiltonian_is_the_default_and_agrees_with_penzl(make):
    sys = make()
    res, h = _run(sys, "auto")
    strategy = h.steps[0]["shift_strategy"]
    assert strategy["mode"] == "cached-hamiltonian"
    assert h.converged and h.certified_residual <= 1e-10
    assert strategy["factor_solve_ratio"] > 0 and strategy["snap_radius"] in (np.inf, 0.1)
    K_dense = lqr_dense(sys, 1.0)[0]
    assert np.linalg.norm(res.K - K_dense) / np.linalg.norm(K_dense) < 1e-8
    ref, h_penzl = _run(make(), "penzl")
    assert np.linalg.norm(res.K - ref.K) / np.linalg.norm(ref.K) < 1e-8
    if strategy["snap_radius"] == np.inf and "renewed_from" not in strategy:  # none beyond the Penzl pass
        assert h.profile["radi"]["factorizations"] <= h_penzl.profile["radi"]["factorizations"]


def test_policy_falls_back_to_penzl_and_gives_up_after_two_slow_snapped_passes():
    from descriptorlqr.equations.cached_shifts import MAX_SNAP_FAILURES, CachedHamiltonian

    penzl = np.array([-1.0, -2.0, -3.0])
    policy = CachedHamiltonian(penzl, None)
    for s in penzl:
        policy.solved(s)

    def propose():
        return np.array([-2.1])

    # after the Penzl pass (3 steps, 1 -> 1e-3): snapped
    assert np.array_equal(policy.next_pass(propose, steps=3, residual=1e-3), [-2.0])
    # the snapped step reduced the residual less than a Penzl step did: a Penzl pass
    assert np.array_equal(policy.next_pass(propose, steps=4, residual=5e-4), penzl)
    # that Penzl pass: snapping again
    assert np.array_equal(policy.next_pass(propose, steps=7, residual=5e-7), [-2.0])
    assert np.array_equal(policy.next_pass(propose, steps=8, residual=4e-7), penzl)  # second slow one
    assert policy.failures == MAX_SNAP_FAILURES and policy.info["gave_up_snapping"]
    # from now on Penzl passes only, however fast the last one was
    assert np.array_equal(policy.next_pass(propose, steps=11, residual=1e-12), penzl)
    assert policy.info["penzl_passes"] == 3


class _Counted:
    """An operator whose counters say a factorisation cost ``ratio`` solve calls (its solver counts no operations)."""

    def __init__(self, flops=None, substitution_flops=None):
        self.counts = {}
        self.stats = self
        self.flops, self.substitution_flops = flops, substitution_flops

    def as_dict(self):
        return dict(self.counts)

    def factor_cost(self):
        return FactorCost(1000, 0, 10**9, factor_flops=self.flops, substitution_flops=self.substitution_flops)

    def cost(self, calls, factorizations, ratio, columns=1):
        self.counts = {"solve_calls": calls, "solved_columns": columns * calls, "solve_seconds": 0.01 * calls,
                       "factorizations": factorizations, "factor_seconds": 0.01 * ratio * factorizations}


def _give_up(policy, propose):
    """Two snapped passes slower than the Penzl pass before each: snapping gives up."""
    penzl = policy.penzl
    policy.next_pass(propose, steps=3, residual=1e-3)
    policy.next_pass(propose, steps=4, residual=5e-4)
    policy.next_pass(propose, steps=7, residual=5e-7)
    return policy.next_pass(propose, steps=8, residual=4e-7), penzl


@pytest.mark.parametrize("ratio, renews", [(2.0, True), (5.0, True), (20.0, False)])
def test_policy_renews_its_shifts_after_giving_up_where_factorisations_are_cheap(ratio, renews):
    from descriptorlqr.equations.cached_shifts import (
        RENEW_PAYS,
        RENEW_SNAP_RADIUS,
        WIDE_SNAP_FROM,
        WIDE_SNAP_RADIUS,
        CachedHamiltonian,
    )

    operator = _Counted()
    penzl = np.array([-1.0, -2.0, -3.0])
    policy = CachedHamiltonian(penzl, operator)
    for s in penzl:
        policy.solved(s)
    operator.cost(calls=3, factorizations=3, ratio=ratio)  # the first pass: three shifts, three calls
    proposals = [np.array([-2.1])] * 2 + [np.array([-10.0, -2.0 * (1 + RENEW_SNAP_RADIUS / 3)]),
                                          np.array([-14.5, -30.0])]

    def propose():
        return proposals.pop(0)

    after, _ = _give_up(policy, propose)
    assert policy.info["gave_up_snapping"] and policy.info["factor_solve_ratio"] == pytest.approx(ratio)
    assert (ratio <= RENEW_PAYS) == renews
    if not renews:  # Penzl to the end
        assert np.array_equal(after, penzl) and "renewed_from" not in policy.info
        return
    assert policy.info["renewed_from"] == 8
    # -10 is far from every cached shift: its own factorisation; the other lies within the radius of -2
    assert np.array_equal(after, [-10.0, -2.0])
    # the next pass may snap to the last renewed pass's -10 (31 % from -14.5: only with the wide
    # radius of expensive factorisations), never to a far one (-30)
    wide = ratio >= WIDE_SNAP_FROM
    assert RENEW_SNAP_RADIUS < 4.5 / 14.5 < WIDE_SNAP_RADIUS < 20 / 30
    expected = [-10.0 if wide else -14.5, -30.0]
    assert np.array_equal(policy.next_pass(propose, steps=10, residual=1e-9), expected)
    state = policy.state()
    again = CachedHamiltonian(np.array([-1.0]), operator)
    again.restore(state)
    assert again.renewing and np.array_equal(again.last, expected) and again.ratio == pytest.approx(ratio)


@pytest.mark.parametrize("flops, source", [(4e9, "operations"), (None, "timings")])
def test_a_factorisations_cost_is_counted_from_operations_where_the_solver_reports_them(flops, source):
    """The count decides, whatever the timings say; a solver without counts is timed."""
    substitution, columns = 2 * 1.6e7, 9  # a level-4-sized factor: 254 flops per entry, nine columns per call
    operator = _Counted(flops, substitution)
    policy = CachedHamiltonian(np.array([-1.0, -2.0, -3.0]), operator)
    for s in policy.penzl:
        policy.solved(s)
    operator.cost(calls=3, factorizations=3, ratio=1.5, columns=columns)  # timed: below WIDE_SNAP_FROM
    _give_up(policy, lambda: np.array([-2.1]))
    counted = FLOP_TIME_SCALE * 4e9 / (substitution * columns)
    assert counted > WIDE_SNAP_FROM > 1.5
    assert policy.info["factor_solve_ratio_from"] == source and policy.info["timed_factor_solve_ratio"] == 1.5
    assert policy.ratio == pytest.approx(counted if source == "operations" else 1.5)


@pytest.mark.skipif("pardiso" not in available_backends(), reason="MKL PARDISO not available")
def test_with_pardiso_the_shift_path_does_not_depend_on_the_timings():
    """Two runs on PARDISO: the same counted ratio, the same steps, the dense K."""
    def run():
        sys = random_index2(300, 40, unstable=[0.3, 0.2 + 2j], seed=1).with_backend("pardiso")
        res, h = _run(sys, "cached-hamiltonian")
        return sys, res, h

    (sys, res, h), (_, again, h2) = run(), run()
    strategy = h.steps[0]["shift_strategy"]
    assert strategy["factor_solve_ratio_from"] == "operations"
    assert strategy["factor_solve_ratio"] == h2.steps[0]["shift_strategy"]["factor_solve_ratio"]
    assert sys.operator.factor_cost().factor_flops > 0
    assert h.steps[0]["adi_steps"] == h2.steps[0]["adi_steps"]
    assert np.linalg.norm(res.K - again.K) <= 1e-12 * np.linalg.norm(res.K)
    assert h.converged and h.certified_residual <= 1e-10
    K_dense = lqr_dense(random_index2(300, 40, unstable=[0.3, 0.2 + 2j], seed=1), 1.0)[0]
    assert np.linalg.norm(res.K - K_dense) / np.linalg.norm(K_dense) < 1e-8


def test_renewal_after_giving_up_converges_to_the_dense_answer_with_fewer_steps(monkeypatch):
    """Where snapping to the few cached shifts falls behind, renewal ends with fewer steps than Penzl."""
    from descriptorlqr.equations import cached_shifts

    def run(renew_pays):
        monkeypatch.setattr(cached_shifts, "RENEW_PAYS", renew_pays)
        sys = random_index2(300, 40, unstable=[0.3, 0.2 + 2j], seed=1)
        return _run(sys, "cached-hamiltonian")

    renewed, h = run(np.inf)  # any factorisation cost pays
    penzl, h_penzl = run(0.0)  # none does: Penzl to the end
    assert h.steps[0]["shift_strategy"]["gave_up_snapping"] and h_penzl.steps[0]["shift_strategy"]["gave_up_snapping"]
    assert "renewed_from" in h.steps[0]["shift_strategy"] and "renewed_from" not in h_penzl.steps[0]["shift_strategy"]
    K_dense = lqr_dense(random_index2(300, 40, unstable=[0.3, 0.2 + 2j], seed=1), 1.0)[0]
    for res, hist in ((renewed, h), (penzl, h_penzl)):
        assert hist.converged and hist.certified_residual <= 1e-10
        assert np.linalg.norm(res.K - K_dense) / np.linalg.norm(K_dense) < 1e-8
    assert h.steps[0]["adi_steps"] < 0.9 * h_penzl.steps[0]["adi_steps"]  # 121 against 160


def test_hamiltonian_shifts_depend_on_the_span_only():
    """Scaled, mixed and repeated columns span the same space: the same proposals, as from an orthonormal basis."""
    from descriptorlqr.equations.radi import hamiltonian_shifts
    from descriptorlqr.synthetic import random_ode

    sys = random_ode(120, unstable=[0.3, 0.1 + 1j], mass="spd", seed=2)
    rng = np.random.default_rng(7)
    Q = rng.standard_normal((120, 12))
    K, R = rng.standard_normal((sys.ninputs, 120)), rng.standard_normal((120, 3))
    orthonormal, _ = np.linalg.qr(Q)
    mixed = Q @ (rng.standard_normal((12, 12)) * np.logspace(0, -5, 12))  # columns of sizes 1 … 1e-5
    repeated = np.hstack([Q, 1e-3 * Q[:, :4]])  # rank 12 in 16 columns
    reference = np.sort_complex(hamiltonian_shifts(sys, orthonormal, K, R))
    assert reference.size == 8
    for basis in (Q, mixed, repeated):
        shifts = np.sort_complex(hamiltonian_shifts(sys, basis, K, R))
        assert shifts.size == reference.size and np.max(np.abs(shifts - reference) / np.abs(reference)) < 1e-8
