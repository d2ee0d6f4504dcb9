"""Physics of the linearised model: critical Reynolds number, shedding frequency, state relation."""

import numpy as np
import pytest

from descriptorlqr import von_karman
from descriptorlqr.flows.steady import solve_steady


def _unstable(model):
    lam = model.sys.eigs(k=12, sigma=0.5 + 3j)
    lam = np.concatenate([lam, lam.conj()])
    lam = lam[lam.real > 0]
    return np.unique(np.round(lam, 10))


@pytest.mark.parametrize("level", [0, 1])
def test_critical_reynolds_between_200_and_300(level, model_factory):
    make = model_factory if level == 0 else (lambda Re: von_karman(level=1, Re=Re))
    stable = make(200.0)
    assert _unstable(stable).size == 0
    m300 = make(300.0)
    unstable = _unstable(m300)
    print(f"level {level}, Re=300 unstable pair: {unstable}")
    assert unstable.size == 2
    assert unstable[0] == pytest.approx(np.conj(unstable[1]))
    # shedding frequency of the prototype / literature: Im λ ≈ 4.2
    assert 3.8 < abs(unstable[0].imag) < 4.6


def test_level1_steady_converges_for_paper_reynolds_numbers():
    for Re in (100.0, 200.0, 300.0, 400.0, 500.0):
        m = von_karman(level=1, Re=Re)
        print(f"Re={Re:g}: steady residual {m.steady.residual:.2e} in {len(m.steady.history)} Newton iterations")
        assert m.steady.residual < 1e-10


def test_level0_one_unstable_pair_up_to_500(model_factory):
    for Re in (400.0, 500.0):
        u = _unstable(model_factory(Re))
        print(f"level 0, Re={Re:g}: unstable {u}")
        assert u.size == 2


def test_steady_state_nonconvergence_raises(model_factory):
    from descriptorlqr.errors import ConvergenceError

    m = model_factory(100.0)
    bv = m.w_full.copy()
    with pytest.raises(ConvergenceError, match="did not converge") as info:
        solve_steady(m.fe, m.dirichlet, bv, 300.0, maxiter=1, path=[300.0])
    assert info.value.history


def _implicit_euler(A, G, M, rhs_mom, rhs_div, dt, steps, solve_factory):
    """Steps of (M/dt - A) z - G p = M z_old/dt + f, Gᵀ z = g with constant data."""
    import scipy.sparse as sp

    F = sp.bmat([[M / dt - A, -G], [-G.T, None]], format="csr")
    fac = solve_factory(F)
    n = M.shape[0]
    z = np.zeros(n)
    out = []
    for _ in range(steps):
        sol = fac.solve(np.concatenate([M @ z / dt + rhs_mom, -rhs_div]))
        z = sol[:n]
        out.append(z)
    return np.array(out)


def test_model_state_is_leray_part_of_boundary_controlled_perturbation(model_factory):
    """Step in u at Re = 100: model vs the linearised FE equations with Dirichlet data u·q_i."""
    from descriptorlqr.linalg.backends import factorize

    m = model_factory(100.0)
    sys = m.sys
    u = np.array([1e-2, -0.5e-2])
    dt, steps = 0.05, 200
    K, R = m.fe.convection_matrices(m.w_full)
    A_all = -(m.fe.S / m.Re + K + R).tocsr()
    feed = m.feed @ u
    # physical perturbation: free DOFs driven by the Dirichlet data on Γ_feed
    z_phys = _implicit_euler(sys.A, sys.G, sys.M, -(A_all[m.free] @ -feed), -(m.fe.D.T @ feed),
                             dt, steps, factorize)
    # model: M x' = A x + G p + B u, Gᵀ x = 0
    x_model = _implicit_euler(sys.A, sys.G, sys.M, sys.B @ u, np.zeros(sys.n_p), dt, steps, factorize)
    y_phys = z_phys @ sys.C.T
    y_model = x_model @ sys.C.T
    y_leray = sys.project_velocity(z_phys.T).T @ sys.C.T
    feedthrough = m.feedthrough @ u
    scale = np.abs(y_phys).max()
    exact = np.abs(y_model + feedthrough - y_phys).max() / scale
    leray = np.abs(y_model - y_leray).max() / scale
    plain = np.abs(y_model - y_phys).max() / scale
    steady_gap = np.abs(y_model[-1] - y_phys[-1]).max() / np.abs(y_phys[-1]).max()
    print(f"max |y_model + D u - y_phys| / max|y_phys| = {exact:.2e}")
    print(f"max |y_model - C Πᵀ z_phys| / max|y_phys| = {leray:.2e}")
    print(f"without feedthrough: transient {plain:.2e}, steady state {steady_gap:.2e}")
    # measured: the relation z = x + (I - Πᵀ) V u is exact (rounding only)
    assert exact < 1e-9
    assert leray < 1e-9
    # the model output without feedthrough misses the non-solenoidal lifting at the probes:
    # measured 0.11 of the peak output over the run and 1.8 of the steady-state output on level 0
    # (the steady response at the probes is small, the potential-flow part is not); bounded
    # here so that a change of the lifting or the probes is noticed
    assert 0.05 < plain < 0.3
    assert 1.0 < steady_gap < 3.0
    # a wrong sign or scale of B is caught
    x_wrong = _implicit_euler(sys.A, sys.G, sys.M, -sys.B @ u, np.zeros(sys.n_p), dt, steps, factorize)
    assert np.abs(x_wrong @ sys.C.T + feedthrough - y_phys).max() / scale > 0.5


@pytest.mark.slow
def test_critical_reynolds_number_of_level0():
    """Regula falsi on the rightmost eigenvalue: the level-0 vortex street loses stability at Re 290.9."""
    from descriptorlqr.errors import ControlArgument
    from descriptorlqr.flows.stability import critical_reynolds

    crit = critical_reynolds(lambda Re: von_karman(level=0, Re=Re), (200.0, 300.0))
    print(f"Re_c = {crit.Re:.2f}, Hopf frequency {crit.eigenvalue.imag:.4f}, {len(crit.evaluations)} models")
    assert 289.0 < crit.Re < 293.0 and 4.15 < crit.eigenvalue.imag < 4.25
    with pytest.raises(ControlArgument, match="does not bracket"):
        critical_reynolds(lambda Re: von_karman(level=0, Re=Re), (100.0, 200.0))
