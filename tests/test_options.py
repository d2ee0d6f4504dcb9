"""No documented keyword of a public entry point is dropped without a word: each one is used or refused.

For every public solver entry point, each keyword of its signature has a check here: given a
value other than its default, the call either shows the keyword's effect (in the result, the
history, the output, or — for options of the large-scale searches — in what reaches the search)
or raises ``ControlArgument`` naming it.  ``test_every_keyword_has_a_check`` fails when an entry
point gains a keyword without one.
"""

from __future__ import annotations

import inspect
import warnings

import numpy as np
import pytest
import scipy.linalg as sla

import descriptorlqr as dl
from descriptorlqr import spectrum, synthetic
from descriptorlqr.compensator import full as full_order
from descriptorlqr.equations import newton


@pytest.fixture(scope="module")
def ode():
    """A small ODE (analysed densely) with one unstable eigenvalue."""
    return synthetic.random_ode(12, unstable=[0.3], seed=0)


@pytest.fixture(scope="module")
def large():
    """An ODE with more states than the dense eigen-analysis takes: the searches run."""
    return synthetic.far_diagonal_ode(1200)


def _history(call):
    """The history of a run, whether it returned or raised with one."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return call().history
    except (dl.ConvergenceError, dl.StabilityError) as exc:
        return exc.history


def _rel(a, b) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def _dense_kalman(sys, Bw, QN, RN):
    """``L = P Cᵀ RN⁻¹`` of the filter CARE ``A P + P Aᵀ + Bw QN Bwᵀ − P Cᵀ RN⁻¹ C P = 0`` (M = I)."""
    A, C = sys.A.toarray(), sys.C
    P = sla.solve_continuous_are(A.T, C.T, Bw @ QN @ Bw.T, RN)
    return P @ C.T @ np.linalg.inv(RN)


class _Spy:
    """Records the arguments of the calls of a function it wraps, by name (positional ones too)."""

    def __init__(self, func):
        self.func, self.calls = func, []
        self._signature = inspect.signature(func)

    def __call__(self, *args, **kwargs):
        named = dict(self._signature.bind(*args, **kwargs).arguments)
        for name, parameter in self._signature.parameters.items():
            if parameter.kind is parameter.VAR_KEYWORD:
                named.update(named.pop(name, {}))
        self.calls.append(named)
        return self.func(*args, **kwargs)


# -- lqr ---------------------------------------------------------------------------------------
def check_lqr_Q(ode, tmp_path, capsys, monkeypatch):
    Q = np.diag(np.arange(12.0))  # singular: python-control's state weight
    res = dl.lqr(ode, Q=Q)
    assert res.history.weights["Q"] == "state"
    assert _rel(res.K, dl.lqr(ode, Q_factor=np.diag(np.sqrt(np.arange(12.0)))[:, 1:]).K) < 1e-10


def check_lqr_Qy(ode, tmp_path, capsys, monkeypatch):
    res = dl.lqr(ode, Qy=np.diag([1.0, 2.0, 3.0]))
    assert res.history.weights["Q"] == "output" and _rel(res.K, dl.lqr(ode).K) > 1e-3


def check_lqr_Q_factor(ode, tmp_path, capsys, monkeypatch):
    F = ode.C.T @ np.diag([1.0, 2.0, 3.0])
    assert _rel(dl.lqr(ode, Q_factor=F).K, dl.lqr(ode, Qy=np.diag([1.0, 4.0, 9.0])).K) < 1e-10


def check_lqr_integral_action(ode, tmp_path, capsys, monkeypatch):
    res = dl.lqr(ode, np.eye(13), integral_action=ode.C[:1])
    assert res.K.shape == (2, 13) and res.E.real.max() < 0 and res.E.size == 13


def check_lqr_R(ode, tmp_path, capsys, monkeypatch):
    res = dl.lqr(ode, R=np.diag([2.0, 0.5]))
    assert res.history.weights["R"] == "matrix" and _rel(res.K, dl.lqr(ode).K) > 1e-3


def check_lqr_lam(ode, tmp_path, capsys, monkeypatch):
    res = dl.lqr(ode, lam=3.0)
    assert res.history.weights["lam"] == 3.0 and _rel(res.K, dl.lqr(ode).K) > 1e-3


def check_lqr_N(ode, tmp_path, capsys, monkeypatch):
    N = 0.1 * ode.C.T[:, :2]
    X = sla.solve_continuous_are(ode.A.toarray(), ode.B, np.eye(12), np.eye(2), s=N)
    assert _rel(dl.lqr(ode, np.eye(12), N=N).K, ode.B.T @ X + N.T) < 1e-8


def check_lqr_K0(ode, tmp_path, capsys, monkeypatch):
    K0 = dl.lqr(ode).K
    assert dl.lqr(ode, K0=K0, method="newton-adi").history.K0_source == "user"


def check_lqr_method(ode, tmp_path, capsys, monkeypatch):
    assert dl.lqr(ode, method="radi").history.method == "radi"


def check_lqr_tol(ode, tmp_path, capsys, monkeypatch):
    loose = dl.lqr(ode, method="radi", tol=1e-4).history
    tight = dl.lqr(ode, method="radi").history
    assert loose.certified_residual <= 1e-4 and loose.steps[0]["adi_steps"] < tight.steps[0]["adi_steps"]


def check_lqr_maxiter(ode, tmp_path, capsys, monkeypatch):
    h = _history(lambda: dl.lqr(ode, method="radi", maxiter=2))
    assert h.steps[0]["adi_steps"] <= 2 and not h.converged


def check_lqr_shifts(ode, tmp_path, capsys, monkeypatch):
    h = dl.lqr(ode, method="radi", shifts=[-1.0, -2.0]).history
    np.testing.assert_allclose(h.shifts, [-1.0, -2.0])


def check_lqr_num_shifts(ode, tmp_path, capsys, monkeypatch):
    h = dl.lqr(ode, method="radi", shifts="penzl", num_shifts=3).history
    assert h.shift_memory["num_shifts"] == 3 and len(h.shifts) <= 4
    with pytest.raises(dl.ControlArgument, match="num_shifts .* not used with given shifts"):
        dl.lqr(ode, method="radi", shifts=[-1.0], num_shifts=3)


def check_lqr_kchange_tol(ode, tmp_path, capsys, monkeypatch):
    stopped = _history(lambda: dl.lqr(ode, method="newton-adi", kchange_tol=0.9))
    assert len(stopped.steps) < len(dl.lqr(ode, method="newton-adi").history.steps)


def check_lqr_line_search(ode, tmp_path, capsys, monkeypatch):
    spy = _Spy(newton.line_search_step)
    monkeypatch.setattr(newton, "line_search_step", spy)
    dl.lqr(ode, method="newton-adi", line_search=False)
    assert not spy.calls
    _history(lambda: dl.lqr(ode, method="newton-adi", adi_tol=1e-3, line_search=True))  # off by default there
    assert spy.calls


def check_lqr_adi_tol(ode, tmp_path, capsys, monkeypatch):
    h = dl.lqr(ode, method="newton-adi", adi_tol="exact").history
    assert all(s["adi_tol"] == pytest.approx(1e-11) for s in h.steps)


def check_lqr_adi_maxiter(ode, tmp_path, capsys, monkeypatch):
    h = _history(lambda: dl.lqr(ode, method="newton-adi", adi_maxiter=1))
    assert all(s["adi_steps"] <= 2 for s in h.steps)


def check_lqr_adi_kchange_tol(ode, tmp_path, capsys, monkeypatch):
    settled = _history(lambda: dl.lqr(ode, method="newton-adi", adi_kchange_tol=0.5))
    default = dl.lqr(ode, method="newton-adi").history
    assert max(s["adi_steps"] for s in settled.steps) < max(s["adi_steps"] for s in default.steps)


def check_lqr_checkpoint(ode, tmp_path, capsys, monkeypatch):
    path = tmp_path / "newton.npz"
    dl.lqr(ode, method="newton-adi", checkpoint=path)
    assert path.exists()
    with pytest.raises(dl.ControlArgument, match="takes no checkpoint"):
        dl.lqr(ode, method="dense", checkpoint=tmp_path / "dense.npz")


def check_lqr_backend(ode, tmp_path, capsys, monkeypatch):
    from descriptorlqr.linalg.backends import available_backends

    other = [b for b in available_backends() if b not in (ode.operator.backend, "petsc")]
    for backend in other:  # not the default: the choice shows
        assert dl.lqr(ode, method="radi", backend=backend).history.backend == backend
    with pytest.raises(dl.ControlArgument, match="backend must be one of"):
        dl.lqr(ode, backend="mumps")


def check_lqr_verbose(ode, tmp_path, capsys, monkeypatch):
    for method in ("newton-adi", "radi", "dense"):
        dl.lqr(ode, method=method, verbose=True, progress=False)
        assert "rel. residual" in capsys.readouterr().out, method
    with pytest.raises(dl.ControlArgument, match="verbose must be True or False"):
        dl.lqr(ode, verbose="no")


def check_lqr_progress(ode, tmp_path, capsys, monkeypatch):
    dl.lqr(ode, method="radi", progress=True)
    assert "digits" in capsys.readouterr().err
    with pytest.raises(dl.ControlArgument, match="progress must be None, True or False"):
        dl.lqr(ode, progress="yes")


def check_lqr_on_failure(ode, tmp_path, capsys, monkeypatch):
    with pytest.warns(RuntimeWarning, match="did not converge"):
        res = dl.lqr(ode, method="radi", maxiter=2, on_failure="warn")
    assert not res.history.converged


def check_lqr_factor(ode, tmp_path, capsys, monkeypatch):
    for method in ("newton-adi", "radi", "dense"):
        res = dl.lqr(ode, method=method, factor=False)
        assert res.S is None and res.history.converged, method


def check_lqr_search_shifts(ode, tmp_path, capsys, monkeypatch):
    _search_option(ode, monkeypatch, lambda sys, **kw: dl.lqr(sys, method="radi", **kw), "search_shifts", [30.5],
                   _has_shift(30.5))


# -- the other entry points --------------------------------------------------------------------
def check_care_Q(ode, tmp_path, capsys, monkeypatch):
    Q = ode.C.T @ np.diag([1.0, 2.0, 3.0]) @ ode.C
    assert _rel(dl.care(ode, Q)[2], dl.lqr(ode, Qy=np.diag([1.0, 2.0, 3.0])).K) < 1e-10


def check_care_S(ode, tmp_path, capsys, monkeypatch):
    S = 0.1 * ode.C.T[:, :2]
    assert _rel(dl.care(ode, np.eye(12), S=S)[2], dl.lqr(ode, np.eye(12), N=S).K) < 1e-12


def check_care_E(ode, tmp_path, capsys, monkeypatch):
    A = ode.A.toarray()
    with pytest.raises(dl.ControlArgument, match="E is for care"):
        dl.care(ode, E=np.eye(12))
    X, L, G = dl.care(A, ode.B, np.eye(12), E=2.0 * np.eye(12))
    X1, _, G1 = dl.care(A / 2.0, ode.B / 2.0, np.eye(12))  # divided by E = 2 I: X1 = 4 X, the same gain
    assert _rel(G, G1) < 1e-8 and _rel(4.0 * X, X1) < 1e-8


def check_care_stabilizing(ode, tmp_path, capsys, monkeypatch):
    with pytest.raises(dl.ControlArgument, match="stabilizing must be True"):
        dl.care(ode, stabilizing=False)


def check_care_R(ode, tmp_path, capsys, monkeypatch):
    R = np.diag([2.0, 0.5])
    assert _rel(dl.care(ode, R=R)[2], dl.lqr(ode, R=R).K) < 1e-12


def check_care_kwargs(ode, tmp_path, capsys, monkeypatch):
    S, E, K = dl.care(ode, method="radi", factor=False)
    assert S is None and _rel(K, dl.lqr(ode, method="radi").K) < 1e-8


def check_lqe_Bw(ode, tmp_path, capsys, monkeypatch):
    Bw = np.ones((12, 1))
    L = dl.lqe(ode, Bw=Bw).K
    assert _rel(L, _dense_kalman(ode, Bw, np.eye(1), np.eye(3))) < 1e-8


def check_lqe_qw(ode, tmp_path, capsys, monkeypatch):
    ref = _dense_kalman(ode, ode.B, 5.0 * np.eye(2), np.eye(3))
    assert _rel(dl.lqe(ode, qw=5.0).K, ref) < 1e-8
    assert _rel(dl.lqe(ode, qw=5.0, RN=np.eye(3)).K, ref) < 1e-8  # qw with RN: it used to be dropped
    with pytest.raises(dl.ControlArgument, match="either as qw or as QN"):
        dl.lqe(ode, qw=5.0, QN=np.eye(2))


def check_lqe_rv(ode, tmp_path, capsys, monkeypatch):
    ref = _dense_kalman(ode, ode.B, np.eye(2), 0.01 * np.eye(3))
    assert _rel(dl.lqe(ode, rv=0.01).K, ref) < 1e-8
    assert _rel(dl.lqe(ode, QN=np.eye(2), rv=0.01).K, ref) < 1e-8  # rv with QN: it used to be dropped
    with pytest.raises(dl.ControlArgument, match="either as rv or as RN"):
        dl.lqe(ode, rv=0.01, RN=np.eye(3))


def check_lqe_QN(ode, tmp_path, capsys, monkeypatch):
    QN = np.diag([1.0, 4.0])
    assert _rel(dl.lqe(ode, QN=QN).K, _dense_kalman(ode, ode.B, QN, np.eye(3))) < 1e-8


def check_lqe_RN(ode, tmp_path, capsys, monkeypatch):
    RN = np.diag([0.1, 0.2, 0.3])
    assert _rel(dl.lqe(ode, RN=RN).K, _dense_kalman(ode, ode.B, np.eye(2), RN)) < 1e-8


def check_lqe_NN(ode, tmp_path, capsys, monkeypatch):
    NN = np.full((2, 3), 0.05)
    # the dual problem's cross term: A P + P Aᵀ + B Bᵀ − (P Cᵀ + B NN) RN⁻¹ (C P + NNᵀ Bᵀ) = 0
    P = sla.solve_continuous_are(ode.A.toarray().T, ode.C.T, ode.B @ ode.B.T, np.eye(3), s=ode.B @ NN)
    assert _rel(dl.lqe(ode, NN=NN).K, P @ ode.C.T + ode.B @ NN) < 1e-8


def check_lqe_kwargs(ode, tmp_path, capsys, monkeypatch):
    assert dl.lqe(ode, method="radi").history.method == "radi"
    with pytest.raises(dl.ControlArgument, match=r"lqe\(\) takes no \['lam'\]"):
        dl.lqe(ode, lam=2.0)


def _lqg_spies(monkeypatch):
    spies = _Spy(full_order.lqr), _Spy(full_order.lqe)
    monkeypatch.setattr(full_order, "lqr", spies[0])
    monkeypatch.setattr(full_order, "lqe", spies[1])
    return spies


def check_lqg_Q(ode, tmp_path, capsys, monkeypatch):
    """Q reaches lqr unchanged, as a keyword (its meaning is lqr's: not looked at here), and not lqe."""
    calls, spy = [], _Spy(full_order.lqe)
    monkeypatch.setattr(full_order, "lqr", lambda sys, **kw: calls.append(kw) or dl.lqr(sys))
    monkeypatch.setattr(full_order, "lqe", spy)
    Q = object()
    dl.lqg(ode, Q)
    assert calls[-1]["Q"] is Q and "Q" not in spy.calls[-1]


def check_lqg_R(ode, tmp_path, capsys, monkeypatch):
    R = np.diag([2.0, 0.5])
    comp = dl.lqg(ode, None, R)
    assert _rel(comp.K, dl.lqr(ode, R=R).K) < 1e-12 and _rel(comp.K, dl.lqr(ode).K) > 1e-3


def check_lqg_QN(ode, tmp_path, capsys, monkeypatch):
    QN = np.diag([1.0, 2.0])
    comp = dl.lqg(ode, None, None, QN)
    assert _rel(comp.L, dl.lqe(ode, QN=QN).K) < 1e-12 and _rel(comp.L, dl.lqe(ode).K) > 1e-3
    with pytest.raises(dl.ControlArgument, match="either as qw or as QN"):
        dl.lqg(ode, QN=QN, qw=2.0)


def check_lqg_RN(ode, tmp_path, capsys, monkeypatch):
    RN = np.diag([0.1, 0.2, 0.3])
    comp = dl.lqg(ode, None, None, None, RN)
    assert _rel(comp.L, dl.lqe(ode, RN=RN).K) < 1e-12 and _rel(comp.L, dl.lqe(ode).K) > 1e-3
    with pytest.raises(dl.ControlArgument, match="either as rv or as RN"):
        dl.lqg(ode, RN=RN, rv=0.1)


def check_lqg_lam(ode, tmp_path, capsys, monkeypatch):
    assert _rel(dl.lqg(ode, lam=3.0).K, dl.lqr(ode, lam=3.0).K) < 1e-12


def check_lqg_qw(ode, tmp_path, capsys, monkeypatch):
    assert _rel(dl.lqg(ode, qw=5.0).L, dl.lqe(ode, qw=5.0).K) < 1e-12


def check_lqg_rv(ode, tmp_path, capsys, monkeypatch):
    assert _rel(dl.lqg(ode, rv=0.01).L, dl.lqe(ode, rv=0.01).K) < 1e-12


def check_lqg_Bw(ode, tmp_path, capsys, monkeypatch):
    Bw = np.ones((12, 1))
    assert _rel(dl.lqg(ode, Bw=Bw).L, dl.lqe(ode, Bw=Bw).K) < 1e-12


def check_lqg_feedthrough(ode, tmp_path, capsys, monkeypatch):
    D = np.full((3, 2), 0.5)
    assert np.array_equal(dl.lqg(ode, feedthrough=D).D, D)


def check_lqg_noise(ode, tmp_path, capsys, monkeypatch):
    comp = dl.lqg(ode, noise=0.1)
    quiet = dl.lqg(ode)
    y, u = np.ones(3), np.zeros(2)
    assert not np.allclose(comp.step(y, u, 0.1), quiet.step(y, u, 0.1))


def check_lqg_seed(ode, tmp_path, capsys, monkeypatch):
    y, u = np.ones(3), np.zeros(2)
    first, second = dl.lqg(ode, noise=0.1, seed=1), dl.lqg(ode, noise=0.1, seed=2)
    assert not np.allclose(first.step(y, u, 0.1), second.step(y, u, 0.1))


def check_lqg_method(ode, tmp_path, capsys, monkeypatch):
    spies = _lqg_spies(monkeypatch)
    dl.lqg(ode, method="radi")
    assert all(spy.calls[-1]["method"] == "radi" for spy in spies)


def check_lqg_kwargs(ode, tmp_path, capsys, monkeypatch):
    spies = _lqg_spies(monkeypatch)
    dl.lqg(ode, tol=1e-9)
    assert all(spy.calls[-1]["tol"] == 1e-9 for spy in spies)
    with pytest.raises(dl.ControlArgument, match=r"takes no \['checkpoint'\]"):
        dl.lqg(ode, checkpoint=tmp_path / "both.npz")  # it would be shared by the two solves


def check_lyap_W(ode, tmp_path, capsys, monkeypatch):
    stable = synthetic.random_ode(12, seed=0)
    S = dl.lyap(stable, stable.B)
    X, A = S.Z @ S.Z.T, stable.A.toarray()
    assert np.linalg.norm(A.T @ X + X @ A + stable.B @ stable.B.T) < 1e-10 * np.linalg.norm(stable.B @ stable.B.T)


def check_lyap_transpose(ode, tmp_path, capsys, monkeypatch):
    stable = synthetic.random_ode(12, seed=0)
    X = dl.lyap(stable, stable.B, transpose=False).Z
    X = X @ X.T
    A = stable.A.toarray()
    assert np.linalg.norm(A @ X + X @ A.T + stable.B @ stable.B.T) < 1e-10 * np.linalg.norm(stable.B @ stable.B.T)


def check_lyap_K(ode, tmp_path, capsys, monkeypatch):
    K = dl.lqr(ode).K
    S = dl.lyap(ode, ode.C.T, K=K)
    X = S.Z @ S.Z.T
    F = (ode.A.toarray() - ode.B @ K).T
    assert np.linalg.norm(F @ X + X @ F.T + ode.C.T @ ode.C) < 1e-10 * np.linalg.norm(ode.C.T @ ode.C)


def check_lyap_shifts(ode, tmp_path, capsys, monkeypatch):
    stable = synthetic.random_ode(12, seed=0)
    S = dl.lyap(stable, stable.C.T, shifts=[-1.0, -3.0])
    assert set(np.round(S.adi.shifts_used, 12)) <= {-1.0, -3.0}
    assert dl.lyap(stable, stable.C.T, shifts="projection").certificate.residual < 1e-12
    with pytest.raises(dl.ControlArgument, match="open left half-plane"):
        dl.lyap(stable, stable.C.T, shifts=[1.0])


def check_lyap_tol(ode, tmp_path, capsys, monkeypatch):
    stable = synthetic.random_ode(12, seed=0)
    assert dl.lyap(stable, stable.C.T, tol=1e-4).adi.steps < dl.lyap(stable, stable.C.T).adi.steps


def check_lyap_maxiter(ode, tmp_path, capsys, monkeypatch):
    stable = synthetic.random_ode(12, seed=0)
    with pytest.raises(dl.ConvergenceError):
        dl.lyap(stable, stable.C.T, maxiter=2)


def check_lyap_raise_on_failure(ode, tmp_path, capsys, monkeypatch):
    stable = synthetic.random_ode(12, seed=0)
    S = dl.lyap(stable, stable.C.T, maxiter=2, raise_on_failure=False)
    assert S.adi.steps <= 2 and not S.adi.converged


def _search_option(ode, monkeypatch, entry, keyword: str, value, reached) -> None:
    """A search option is refused on a system analysed densely and reaches the searches of a large one."""
    with pytest.raises(dl.ControlArgument, match=f"{keyword} guides"):
        entry(ode, **{keyword: value})
    spy = _Spy(spectrum.rational_search)
    monkeypatch.setattr(spectrum, "rational_search", spy)
    entry(synthetic.far_diagonal_ode(1200), **{keyword: value})
    assert any(reached(call) for call in spy.calls), (entry, keyword)


def _has_shift(value):
    return lambda call: any(abs(s - value) < 1e-12 for s in call["shifts"])


def check_bernoulli_search_shifts(ode, tmp_path, capsys, monkeypatch):
    _search_option(ode, monkeypatch, dl.bernoulli, "search_shifts", [30.5], _has_shift(30.5))


def check_bernoulli_k(ode, tmp_path, capsys, monkeypatch):
    _search_option(ode, monkeypatch, dl.bernoulli, "k", 4, lambda call: call["k"] == 4)


def check_stabilize_search_shifts(ode, tmp_path, capsys, monkeypatch):
    _search_option(ode, monkeypatch, dl.stabilize, "search_shifts", [30.5], _has_shift(30.5))


def check_stabilize_k(ode, tmp_path, capsys, monkeypatch):
    _search_option(ode, monkeypatch, dl.stabilize, "k", 4, lambda call: call["k"] == 4)


def check_unstable_eigenpairs_search_shifts(ode, tmp_path, capsys, monkeypatch):
    _search_option(ode, monkeypatch, dl.unstable_eigenpairs, "search_shifts", [30.5], _has_shift(30.5))


def check_unstable_eigenpairs_k(ode, tmp_path, capsys, monkeypatch):
    _search_option(ode, monkeypatch, dl.unstable_eigenpairs, "k", 4, lambda call: call["k"] == 4)


def check_unstable_eigenpairs_tol(ode, tmp_path, capsys, monkeypatch):
    _search_option(ode, monkeypatch, dl.unstable_eigenpairs, "tol", 1e-6, lambda call: call["tol"] == 1e-6)


def check_unstable_eigenpairs_detector(ode, tmp_path, capsys, monkeypatch):
    with pytest.raises(dl.ControlArgument, match="detector guides"):
        dl.unstable_eigenpairs(ode, detector=False)
    lam, _, _ = dl.unstable_eigenpairs(synthetic.far_diagonal_ode(1200), detector=False)
    found, _, _ = dl.unstable_eigenpairs(synthetic.far_diagonal_ode(1200))
    assert 30.0 in np.round(found.real, 8) and 30.0 not in np.round(lam.real, 8)  # +30 is far from every shift


def check_finite_eigs_k(ode, tmp_path, capsys, monkeypatch):
    assert dl.finite_eigs(ode, k=3).size == 3


def check_finite_eigs_sigma(ode, tmp_path, capsys, monkeypatch):
    lam = dl.finite_eigs(ode, k=1, sigma=0.31)
    assert abs(lam[0] - 0.3) < 1e-8


def check_finite_eigs_K(ode, tmp_path, capsys, monkeypatch):
    K = dl.lqr(ode).K
    assert abs(dl.finite_eigs(ode, k=1, sigma=0.31, K=K)[0] - 0.3) > 1e-3


def check_finite_eigs_vectors(ode, tmp_path, capsys, monkeypatch):
    lam, V = dl.finite_eigs(ode, k=2, vectors=True)
    A = ode.A.toarray()
    assert np.linalg.norm(A @ V - V * lam) < 1e-8


def check_finite_eigs_transpose(ode, tmp_path, capsys, monkeypatch):
    lam, V = dl.finite_eigs(ode, k=1, sigma=0.31, vectors=True, transpose=True)
    assert np.linalg.norm(ode.A.toarray().T @ V - V * lam) < 1e-8  # a left eigenvector


def check_finite_eigs_tol(ode, tmp_path, capsys, monkeypatch):
    import scipy.sparse.linalg as spla

    spy = _Spy(spla.eigs)
    monkeypatch.setattr(spectrum.spla, "eigs", spy)
    dl.finite_eigs(ode, k=2, tol=1e-6)
    assert spy.calls[-1]["tol"] == 1e-6


def check_finite_eigs_seed(ode, tmp_path, capsys, monkeypatch):
    import scipy.sparse.linalg as spla

    spy = _Spy(spla.eigs)
    monkeypatch.setattr(spectrum.spla, "eigs", spy)
    dl.finite_eigs(ode, k=2, seed=1)
    dl.finite_eigs(ode, k=2, seed=2)
    assert not np.allclose(spy.calls[0]["v0"], spy.calls[1]["v0"])


def check_lqr_dense_lam(ode, tmp_path, capsys, monkeypatch):
    assert _rel(dl.lqr_dense(ode, lam=3.0)[0], dl.lqr(ode, lam=3.0).K) < 1e-8


def check_verify_K(ode, tmp_path, capsys, monkeypatch):
    assert not dl.verify(ode, np.zeros((2, 12)), compare=False).stable


def check_verify_lam(ode, tmp_path, capsys, monkeypatch):
    K, S, _ = dl.lqr(ode, lam=3.0)
    assert dl.verify(ode, K, lam=3.0, S=S, compare=False).residual < 1e-10
    assert dl.verify(ode, K, lam=1.0, S=S, compare=False).residual > 1e-3
    with pytest.raises(dl.ControlArgument, match="lam is used with S or compare"):
        dl.verify(ode, K, lam=3.0, compare=False)


def check_verify_S(ode, tmp_path, capsys, monkeypatch):
    K, S, _ = dl.lqr(ode)
    assert dl.verify(ode, K, S=S, compare=False).residual < 1e-10


def check_verify_compare(ode, tmp_path, capsys, monkeypatch):
    assert dl.verify(ode, dl.lqr(ode).K, compare=True).rel_error_vs_dense < 1e-8
    assert dl.verify(ode, dl.lqr(ode).K, compare=False).rel_error_vs_dense is None


def _reduce_inputs(ode):
    K, S, _ = ode.lqr(lam=1.0)
    L, P, _ = ode.lqe(rv=0.1)
    return K, L, S.Z, P.Z


def check_reduce_lqg_order(ode, tmp_path, capsys, monkeypatch):
    assert dl.reduce_lqg(ode, *_reduce_inputs(ode), order=3).order == 3


def check_reduce_lqg_feedthrough(ode, tmp_path, capsys, monkeypatch):
    D = np.full((3, 2), 0.5)
    assert np.array_equal(dl.reduce_lqg(ode, *_reduce_inputs(ode), order=3, feedthrough=D).D, D)


def check_reduce_lqg_noise(ode, tmp_path, capsys, monkeypatch):
    args = _reduce_inputs(ode)
    noisy, quiet = dl.reduce_lqg(ode, *args, order=3, noise=0.1), dl.reduce_lqg(ode, *args, order=3)
    y, u = np.ones(3), np.zeros(2)
    assert not np.allclose(noisy.step(y, u, 0.1), quiet.step(y, u, 0.1))


def check_reduce_lqg_seed(ode, tmp_path, capsys, monkeypatch):
    args = _reduce_inputs(ode)
    first, second = (dl.reduce_lqg(ode, *args, order=3, noise=0.1, seed=s) for s in (1, 2))
    y, u = np.ones(3), np.zeros(2)
    assert not np.allclose(first.step(y, u, 0.1), second.step(y, u, 0.1))


def check_reduce_lqg_error_bound(ode, tmp_path, capsys, monkeypatch):
    red = dl.reduce_lqg(ode, *_reduce_inputs(ode), error_bound=1e-2)
    assert red.error_bound <= 1e-2 and red.order < ode.nstates


def check_reduce_lqg_check(ode, tmp_path, capsys, monkeypatch):
    args = _reduce_inputs(ode)
    assert dl.reduce_lqg(ode, *args, order=3).loop is not None
    assert dl.reduce_lqg(ode, *args, order=3, check=False).loop is None


def check_reduce_lqg_balancing(ode, tmp_path, capsys, monkeypatch):
    from descriptorlqr.compensator.balancing import LQGBalancing

    K, L, ZX, ZP = _reduce_inputs(ode)
    bal = LQGBalancing(ode, ZX, ZP)
    spy = _Spy(bal.projections)
    monkeypatch.setattr(bal, "projections", spy)
    assert np.allclose(dl.reduce_lqg(ode, K, L, ZX, ZP, order=3, balancing=bal).Ar,
                       dl.reduce_lqg(ode, K, L, ZX, ZP, order=3).Ar)
    assert len(spy.calls) == 1  # the given balancing was used, not a new one


def _parts(ode):
    return dict(M=ode.M, A=ode.A, G=ode.G, B=ode.B, C=ode.C)


def check_DescriptorSystem_backend(ode, tmp_path, capsys, monkeypatch):
    assert dl.DescriptorSystem(**_parts(ode), backend="superlu").operator.backend == "superlu"


def check_DescriptorSystem_memory_budget(ode, tmp_path, capsys, monkeypatch):
    assert dl.DescriptorSystem(**_parts(ode), memory_budget=2**20).operator.memory_budget == 2**20


def check_DescriptorSystem_check_rank(ode, tmp_path, capsys, monkeypatch):
    sys = synthetic.random_index2(30, 5, seed=0)
    G = sys.G.toarray()
    G[:, 1] = G[:, 0]
    parts = dict(M=sys.M, A=sys.A, G=G, B=sys.B, C=sys.C)
    with pytest.raises(dl.ControlArgument, match="full column rank"):
        dl.DescriptorSystem(**parts)
    assert dl.DescriptorSystem(**parts, check_rank=False).n_p == 5


def check_DescriptorSystem_search_shifts(ode, tmp_path, capsys, monkeypatch):
    assert dl.DescriptorSystem(**_parts(ode), search_shifts=[1j]).search_shifts == (1j,)


def check_DescriptorSystem_D(ode, tmp_path, capsys, monkeypatch):
    D = np.full((3, 2), 0.5)
    assert np.array_equal(dl.DescriptorSystem(**_parts(ode), D=D).D, D)


def check_DescriptorSystem_operator(ode, tmp_path, capsys, monkeypatch):
    from descriptorlqr.linalg.ode import ODEOperator

    sys = dl.DescriptorSystem(**_parts(ode), operator=lambda s: ODEOperator(s.M, s.A, backend="superlu"))
    assert not sys.operator_is_builtin and sys.operator.backend == "superlu"


#: The entry points, their positional arguments besides the keywords checked, and each keyword's check.
ENTRY_POINTS = {
    "lqr": (dl.lqr, {"sys"}), "care": (dl.care, {"sys"}), "lqe": (dl.lqe, {"sys"}), "lqg": (dl.lqg, {"sys"}),
    "lyap": (dl.lyap, {"sys"}), "bernoulli": (dl.bernoulli, {"sys"}), "stabilize": (dl.stabilize, {"sys"}),
    "unstable_eigenpairs": (dl.unstable_eigenpairs, {"sys"}), "finite_eigs": (dl.finite_eigs, {"sys"}),
    "lqr_dense": (dl.lqr_dense, {"sys"}), "verify": (dl.verify, {"sys"}),
    "reduce_lqg": (dl.reduce_lqg, {"sys", "K", "L", "ZX", "ZP"}),
    "DescriptorSystem": (dl.DescriptorSystem, {"M", "A", "G", "B", "C"}),
}
CHECKS = {name.removeprefix("check_"): func for name, func in dict(globals()).items() if name.startswith("check_")}


def _keywords(entry: str) -> list[str]:
    func, positional = ENTRY_POINTS[entry]
    return [n for n in inspect.signature(func).parameters if n not in positional | {"self"}]


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
def test_every_keyword_has_a_check(entry):
    missing = [k for k in _keywords(entry) if f"{entry}_{k}" not in CHECKS]
    assert not missing, f"{entry}: no check for the keyword(s) {missing}"


@pytest.mark.parametrize("check", sorted(CHECKS), ids=sorted(CHECKS))
def test_a_keyword_is_used_or_refused(check, ode, tmp_path, capsys, monkeypatch):
    CHECKS[check](ode, tmp_path, capsys, monkeypatch)
