"""The synthetic test family: small ODE and index-2 systems through every method, against dense CARE.

Every case goes through ``newton-adi``, ``radi`` and ``auto``.  A result must have a K within
1e-8 of SciPy's dense CARE on the projected model (an algorithm independent of ours), a certified
residual that meets the tolerance (or, where double precision cannot resolve it, its rounding
floor, with a warning), and a closed loop whose finite eigenvalues — all of them, computed
densely — lie in the open left half-plane.  Cases that no feedback can stabilise must raise
``StabilityError`` naming the eigenvalue.  Then the large-system paths (eigenvalue searches
instead of dense analysis) are forced on the same small systems.
"""

import warnings

import numpy as np
import pytest
import scipy.linalg as sla

import descriptorlqr as dl
from descriptorlqr import spectrum, synthetic
from descriptorlqr.equations import bernoulli as bernoulli_module
from descriptorlqr.equations import certify
from descriptorlqr.operators import feedback_update

TOL = 1e-10


#: The names of :func:`descriptorlqr.synthetic.family`, for the parametrisation.
CASES = ["ode-stable", "ode-issue-seed0", "ode-issue-seed2", "ode-issue-seed7", "ode-spd-mass", "ode-ten-unstable",
         "ode-far-diagonal", "ode-siso", "oseen-square", "index2-random", "index2-nine-unstable"]
METHODS = ("newton-adi", "radi", "auto")


def _dense_K(sys, lam):
    p = sys.projected()
    X = sla.solve_continuous_are(p.A, p.B, lam * p.C.T @ p.C, np.eye(sys.ninputs))
    return (p.B.T @ X) @ (sys.M @ p.T).T


@pytest.fixture(scope="module")
def family():
    """Each case built once, with its dense reference K."""
    cases = synthetic.family()
    assert sorted(cases) == sorted(CASES)
    return {name: (sys, lam, _dense_K(sys, lam)) for name, (sys, lam) in cases.items()}


def _check(sys, lam, Kd, res, name, method, tol=TOL):
    h = res.history
    err = np.linalg.norm(res.K - Kd) / np.linalg.norm(Kd) if np.linalg.norm(Kd) else np.linalg.norm(res.K)
    print(f"{name:22s} {method:10s} -> {h.method:10s} |K-Kd|/|Kd| {err:.1e}  certified {h.certified_residual:.1e} "
          f"(floor {h.certificate['floor']:.0e})  iteration {h.final_residual:.1e}  max Re E {res.E.real.max():+.3f}")
    assert h.converged
    assert err <= 1e-8
    assert h.certified_residual <= tol
    assert h.certificate["method"] == "factored" and h.certificate["k_consistency"] < 1e-8
    # E as python-control gives it: every finite closed-loop eigenvalue (small system), sorted
    assert res.E.size == sys.nstates and np.all(res.E.real < 0)
    assert np.all(np.diff(res.E.real) <= 1e-12)
    p = sys.projected()
    ref = np.linalg.eigvals(p.A - p.B @ (res.K @ p.T))
    assert np.allclose(np.sort_complex(res.E), np.sort_complex(ref), atol=1e-8 * np.abs(ref).max())


#: ``‖X‖ = 10⁶`` and ``‖K‖ = 770``: the residual of the best factor is 1e-9 (extended precision), the
#: certificate's rounding floor 3e-7, so tol = 1e-10 is below what double precision can certify
#: (SciPy's own dense X has 5e-7): the result is certified to the floor instead.
BELOW_FLOOR = ("ode-issue-seed7",)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name", CASES)
def test_family_against_dense(family, name, method):
    sys, lam, Kd = family[name]
    if name in BELOW_FLOOR:
        res = sys.lqr(lam=lam, method=method, tol=TOL)
        c = res.history.certificate
        assert res.history.converged and c["tolerance"] == TOL < c["floor"] == c["target"]
        assert res.history.certified_residual <= c["floor"] and c["backward_error"] < 1e-11
        _check(sys, lam, Kd, res, name, method, tol=c["floor"])
        return
    res = sys.lqr(lam=lam, method=method, tol=TOL)
    _check(sys, lam, Kd, res, name, method)


def test_auto_chooses_dense_for_small_and_radi_for_large(family, monkeypatch):
    from descriptorlqr.equations import api

    sys, lam, _ = family["index2-random"]
    assert sys.lqr(lam=lam).history.method == "dense"
    monkeypatch.setattr(api, "DENSE_LQR_MAX_STATES", 10)
    assert sys.lqr(lam=lam).history.method == "radi"
    K0 = sys.stabilize()
    assert sys.lqr(lam=lam, K0=K0).history.method == "newton-adi"


@pytest.mark.parametrize("method", METHODS)
def test_unstabilisable_mode_is_named(method):
    sys = synthetic.unstabilizable_ode(20, unreachable=0.5)
    with pytest.raises(dl.StabilityError, match=r"0\.5.*cannot be reached from B.*not stabilisable"):
        sys.lqr(lam=1.0, method=method)


def test_the_wrong_answers_of_the_issue_are_gone(family):
    """RADI reported 7.7e-11 / 5.1e-11 / 8.4e-11 here while the true residuals were 0.14 / 0.31 / 15."""
    for name in ("ode-issue-seed0", "ode-issue-seed2", "ode-issue-seed7"):
        sys, lam, Kd = family[name]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = sys.lqr(lam=lam, method="radi", on_failure="warn")
        Z = res.S.Z
        A, B, C = sys.A.toarray(), sys.B, sys.C
        X = Z @ Z.T
        R = lam * C.T @ C + A.T @ X + X @ A - X @ B @ B.T @ X
        dense = np.linalg.norm(R, 2) / np.linalg.norm(lam * C.T @ C, 2)
        print(f"{name}: dense residual of the returned factor {dense:.1e}, certified "
              f"{res.history.certified_residual:.1e}")
        assert dense < 1e-7  # 1e-10 where double precision resolves it; seed 7 has ‖X‖ = 10⁶
        assert np.linalg.norm(res.K - Kd) <= 1e-8 * np.linalg.norm(Kd)


def test_shifts_keep_away_from_the_singular_points(family):
    sys, lam, _ = family["ode-issue-seed0"]
    res = sys.lqr(lam=lam, method="radi")
    lam_u = res.history.open_loop_unstable
    assert lam_u.size == 3
    for z in lam_u:
        gap = np.min(np.abs(res.history.shifts + z))
        assert gap >= 0.25 * abs(z.real) * (1 - 1e-9)  # SHIFT_CLEARANCE of |Re λ_u| from −λ_u


def test_a_failing_feedback_solve_moves_the_shift(family):
    """Right on −λ_u the SMW formula cancels: the solve raises ShiftError and RADI moves the shift."""
    from descriptorlqr.equations.shift_cycle import solve_moving_shift

    sys, lam, _ = family["ode-issue-seed0"]
    bern = sys.bernoulli()
    z = bern.eigenvalues[np.argmin(np.abs(bern.eigenvalues.imag))]  # the real unstable eigenvalue
    shifts = np.array([-z])
    rhs = sys.project_dual(sys.C.T)
    with pytest.raises(dl.ShiftError):
        sys.operator.solve(shifts[0], rhs, update=feedback_update(bern.K0, sys.B, True))
    x, moved = solve_moving_shift(sys, shifts, 0, rhs, transpose=True, K=bern.K0)
    assert moved[0].real < shifts[0].real
    F = sys.A.T.toarray() - bern.K0.T @ sys.B.T + moved[0].real * sys.M.toarray()
    assert np.linalg.norm(F @ x - rhs) <= 1e-11 * np.linalg.norm(F, 1) * np.linalg.norm(x)


def test_a_feedback_solve_survives_a_refactorisation_of_its_shift(family, monkeypatch):
    """A solve whose refinement fails refactorises its shift and drops the SMW data built on the
    old factors (found by benchmarks/dense_crossover.py on a 1850-state Oseen model: KeyError)."""
    sys, _, _ = family["oseen-square"]
    sad = sys.operator
    K = np.random.default_rng(3).standard_normal((sys.ninputs, sys.n_v)) * 1e-2
    rhs = sys.project_dual(sys.C.T)
    expected = sad.solve(-0.7, rhs, update=feedback_update(K, sys.B, True))
    raw = sad.updates.raw_solve

    def refactorising(form, q, *args, **kwargs):
        out = raw(form, q, *args, **kwargs)
        sad.updates.forget(("T", q))  # what replacing the factorisation of this shift does
        return out

    monkeypatch.setattr(sad.updates, "raw_solve", refactorising)
    x = sad.solve(-0.7, rhs, update=feedback_update(K, sys.B, True))
    assert np.linalg.norm(x - expected) <= 1e-10 * np.linalg.norm(expected)


@pytest.fixture()
def large_paths(monkeypatch):
    """Force the searches that large systems use (no dense eigenvalues) on the small systems."""
    monkeypatch.setattr(spectrum, "DENSE_EIG_MAX_STATES", 0)  # bernoulli reads spectrum's threshold


def test_search_finds_a_far_unstable_eigenvalue(large_paths):
    """+30 on a diagonal system is far from every shift: the rightmost search finds it."""
    lam, H, W = spectrum.unstable_eigenpairs(synthetic.far_diagonal_ode())
    assert lam.size == 1 and abs(lam[0] - 30.0) < 1e-10


def test_search_finds_all_24_unstable_modes(large_paths):
    """The search at the origin sees 16; the rounds on the closed loop with K0 find the rest."""
    unstable = list(np.linspace(0.1, 2.0, 12)) + [0.3 + 1j * k for k in range(1, 7)]
    sys = synthetic.random_ode(80, unstable=unstable, seed=4)
    b = sys.bernoulli()
    lam, H = b.eigenvalues, b.H
    expected = np.concatenate([unstable, np.conj(unstable[12:])])
    assert lam.size == 24
    assert max(np.min(np.abs(lam - z)) for z in expected) < 1e-8
    for i in range(lam.size):  # eigenpairs, not just eigenvalues
        assert np.linalg.norm(sys.A @ H[:, i] - lam[i] * (sys.M @ H[:, i])) < 1e-8 * np.linalg.norm(H[:, i])


def test_search_adds_what_the_first_round_missed(large_paths, monkeypatch):
    """An unstable mode the searches at the shifts do not reach (+60) is found by the same space.

    The rational space's infinite pole (the rightmost search) converges it beside 0.3 in the first
    search, so one ``K0`` moves both and one closed-loop search confirms it (it took a second
    ``K0`` and a second closed-loop search when the space had no infinite pole); ARPACK's
    rightmost search on the open loop does not run."""
    sys = synthetic.random_ode(40, unstable=[0.3, 60.0], seed=9)
    calls = []
    real_search = spectrum.closed_loop_unstable

    def recorded(s, K, **kwargs):
        calls.append(bool(np.any(K)))
        return real_search(s, K, **kwargs)

    def open_loop_detector(*args, **kwargs):
        raise AssertionError("the open loop's rightmost search ran")

    monkeypatch.setattr(bernoulli_module, "closed_loop_unstable", recorded)
    monkeypatch.setattr(bernoulli_module, "rightmost_search", open_loop_detector)
    b = sys.bernoulli()
    assert calls == [True]
    assert b.eigenvalues.size == 2 and np.min(np.abs(b.eigenvalues - 60.0)) < 1e-8


def test_radi_converges_from_the_first_search_k0(large_paths):
    """RADI's K0 comes from the first search alone: here it finds 10 of the 12 unstable eigenvalues.

    RADI converges from ``X0`` with ``R(X0) = λCᵀC`` to the stabilising solution all the same
    (the dense CARE's K), and its closed loop is searched; Newton–ADI, whose Lyapunov equations
    need a stabilising K0, still searches K0's closed loop and moves all 12."""
    sys = synthetic.random_ode(60, unstable=list(np.linspace(0.1, 1.0, 10)) + [0.2 + 5j], seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # ill-conditioned: ten unstable modes in [0.1, 1]
        dense = sys.lqr(lam=1.0, method="dense").K
        radi = sys.lqr(lam=1.0, method="radi")
        newton = sys.lqr(lam=1.0, method="newton-adi")
    assert radi.history.open_loop_unstable.size == 10 and newton.history.open_loop_unstable.size == 12
    for res in (radi, newton):
        assert res.history.converged and res.E.real.max() < 0
        assert np.linalg.norm(res.K - dense) / np.linalg.norm(dense) < 1e-9


def test_unreachable_mode_is_named_on_the_large_path(large_paths):
    with pytest.raises(dl.StabilityError, match="cannot be reached"):
        synthetic.unstabilizable_ode(20, unreachable=0.5).bernoulli()


@pytest.mark.parametrize("method", ["radi", "newton-adi"])
@pytest.mark.parametrize("name", ["ode-issue-seed0", "oseen-square", "ode-far-diagonal"])
def test_large_paths_against_dense(family, large_paths, name, method):
    """Searched unstable spectrum, searched closed loop: the same K, E the rightmost found."""
    sys, lam, Kd = family[name]
    res = sys.lqr(lam=lam, method=method)
    h = res.history
    err = np.linalg.norm(res.K - Kd) / np.linalg.norm(Kd)
    print(f"{name} {method} (search paths): |K-Kd|/|Kd| {err:.1e}, certified {h.certified_residual:.1e}, "
          f"E {np.round(res.E[:3], 4)}")
    assert h.converged and err <= 1e-8 and h.certified_residual <= TOL
    assert h.closed_loop["method"] == "search" and 0 < res.E.size <= spectrum.CLOSED_LOOP_COUNT
    p = sys.projected()
    ref = np.linalg.eigvals(p.A - p.B @ (res.K @ p.T))
    ref = ref[np.argsort(-ref.real)]
    assert np.all(np.diff(res.E.real) <= 1e-12) and res.E.real.max() < 0
    assert abs(res.E[0].real - ref[0].real) < 1e-8 * max(1.0, abs(ref[0]))  # the rightmost is found
    assert len({complex(np.round(z, 8)) for z in res.E}) == res.E.size  # no duplicates


def test_factor_free_runs_are_certified_by_the_sketch(family):
    sys, lam, Kd = family["oseen-square"]
    res = sys.lqr(lam=lam, method="radi", factor=False)
    h = res.history
    assert res.S is None and h.certificate["method"] == "sketch" and h.converged
    assert h.certified_residual <= TOL and np.linalg.norm(res.K - Kd) <= 1e-8 * np.linalg.norm(Kd)
    full = sys.lqr(lam=lam, method="radi")
    # the estimate is the recurrence plus a difference that is rounding here: within a few times
    # the factored certificate of the same run
    print(f"sketch {h.certified_residual:.2e}, recurrence {full.history.final_residual:.2e}, "
          f"factored {full.history.certified_residual:.2e}")
    assert full.history.final_residual <= h.certified_residual <= 5 * full.history.certified_residual


@pytest.mark.parametrize("name", ["ode-issue-seed0", "ode-spd-mass", "oseen-square", "index2-random"])
def test_the_sketch_sees_a_wrong_factor_that_the_recurrence_hides(family, name):
    """A factor made wrong on purpose, with a recurrence that claims residual 0: the sketch's
    estimate must be of the size of the factored certificate of that factor."""
    sys, lam, _ = family[name]
    Z = sys.lqr(lam=lam, method="radi").S.Z
    Cp = np.sqrt(lam) * sys.project_dual(sys.C.T)
    for wrong in (Z * (1 + 1e-6), np.hstack([Z, 1e-4 * Z[:, :1]])):
        true = certify.riccati_residual(sys, wrong, Cp).residual
        sketch = certify.ResidualSketch(sys)
        sketch.add(wrong)
        estimate = sketch.estimate(Cp, np.zeros_like, 0.0)
        print(f"{name}: certificate {true:.2e}, sketch {estimate:.2e}")
        assert true > 1e-11 and 0.3 * true <= estimate <= 4 * true


#: Whether the certificate of RADI's factor takes the bound: on oseen-square the Bernoulli head's
#: eigenvectors (converged to about 1e-8) leave a part of ``F̂X̂`` outside the basis at 15 % of the
#: residual in it, and the exact norm is computed (the bound is 2 % above it there).
BOUND_TAKEN = {"ode-issue-seed0": True, "ode-spd-mass": True, "oseen-square": False, "index2-random": True}


@pytest.mark.parametrize("name", sorted(BOUND_TAKEN))
def test_the_residual_bound_is_taken_only_within_one_percent(family, name, monkeypatch):
    """The certificate's bound (``F̂Q̂`` not orthonormalised) is never below the exact norm and,
    where taken without a target, within ``BOUND_SLACK`` of it: RADI's factor, and the same with
    a direction of weight 1e-8 and 1e-4 of ``‖X‖`` added (residuals 1e-8 … 0.2). With
    ``target=tol`` a bound that meets the tolerance is taken (oseen-square's too)."""
    sys, lam, _ = family[name]
    Z = sys.lqr(lam=lam, method="radi").S.Z
    Z = np.hstack(Z) if isinstance(Z, list) else Z
    Cp = np.sqrt(lam) * sys.project_dual(sys.C.T)
    u = sys.operator.solve_mass(sys.operator.apply_M(np.random.default_rng(0).standard_normal((Z.shape[0], 1))))
    u *= np.linalg.norm(Z, 2) / np.linalg.norm(u)
    exacts = []
    for factor in [Z] + [np.hstack([Z, eps * u]) for eps in (1e-4, 1e-2)]:
        cert = certify.riccati_residual(sys, factor, Cp)
        with monkeypatch.context() as m:
            m.setattr(certify, "BOUND_SLACK", -1.0)  # never the bound
            exact = certify.riccati_residual(sys, factor, Cp)
        print(f"{name}: certificate {cert.residual:.6e} (bound {cert.bound}), exact {exact.residual:.6e}")
        assert not exact.bound and exact.residual * (1 - 1e-8) <= cert.residual
        assert cert.residual <= (1 + certify.BOUND_SLACK) * exact.residual
        assert cert.floor == pytest.approx(exact.floor, rel=1e-6)
        assert cert.backward_error == pytest.approx(exact.backward_error, rel=0.02)
        exacts.append((cert.bound, exact.residual))
    assert exacts[0][0] is BOUND_TAKEN[name]
    with_target = certify.riccati_residual(sys, Z, Cp, target=TOL)
    assert with_target.bound and exacts[0][1] <= with_target.residual <= TOL


def test_force_norms_do_not_cancel_on_gradients(family):
    """The sketch's residual columns are mostly gradients ``G μ`` (removed by the projection):
    their projected norm must come from the small solenoidal part, not from a cancelling
    ``fᵀ T Tᵀ f`` (which gave ±1e-10 instead of 5e-16 on level 4)."""
    sys = family["index2-random"][0]
    p = sys.projected()
    rng = np.random.default_rng(0)
    small = sys.M @ (p.T @ rng.standard_normal((sys.nstates, 3)))  # forces with Tᵀ f known
    exact = np.linalg.norm(p.T.T @ small, axis=0)
    gradient = sys.G @ rng.standard_normal((sys.n_p, 3))
    forces = small + 1e6 * gradient * (np.linalg.norm(small) / np.linalg.norm(gradient))
    assert np.allclose(certify.force_norms(sys, forces), exact, rtol=1e-6)


def test_lyap_and_lqe_are_certified(family):
    sys, lam, _ = family["index2-random"]
    K = sys.lqr(lam=lam).K
    S = sys.lyap(sys.C.T, K=K, tol=1e-12)
    assert S.certificate.residual <= 1e-12
    p = sys.projected()
    Ac = p.A - p.B @ (K @ p.T)
    Xd = sla.solve_continuous_lyapunov(Ac.T, -(p.C.T @ p.C))
    X = p.T.T @ sys.M @ S.Z
    assert np.linalg.norm(X @ X.T - Xd) <= 1e-9 * np.linalg.norm(Xd)
    L, P, E = res = sys.lqe(rv=0.5, method="radi")
    Ld = sla.solve_continuous_are(p.A.T, p.C.T, p.B @ p.B.T, 0.5 * np.eye(sys.noutputs))
    Ld = Ld @ p.C.T / 0.5
    assert res.history.certified_residual <= TOL
    assert np.linalg.norm(p.T.T @ L - Ld) <= 1e-8 * np.linalg.norm(Ld)
