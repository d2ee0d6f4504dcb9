import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from descriptorlqr import ControlArgument, ControlDimension, DescriptorSystem, load_mtx, save_mtx
from descriptorlqr.io import load_feedback, load_npz, save_feedback, save_npz


def test_properties(model_factory):
    sys = model_factory(300.0).sys
    assert sys.n_v == sys.M.shape[0] and sys.n_p == sys.G.shape[1]
    assert sys.ninputs == 2 and sys.noutputs == 7
    assert sys.nstates == sys.n_v - sys.n_p
    assert "n_v=" in repr(sys)


def test_projection_divergence_free_and_idempotent(model_factory, rng):
    sys = model_factory(300.0).sys
    v = rng.standard_normal((sys.n_v, 3))
    pv = sys.project_velocity(v)
    div = np.abs(sys.G.T @ pv).max() / np.abs(sys.G.T @ v).max()
    idem = np.abs(sys.project_velocity(pv) - pv).max() / np.abs(pv).max()
    f = rng.standard_normal(sys.n_v)
    pf = sys.project_dual(f)
    print(f"|Gᵀ Πᵀ v| rel {div:.1e}, idempotence {idem:.1e}")
    assert div < 1e-10 and idem < 1e-10
    assert np.abs(sys.project_dual(pf) - pf).max() / np.abs(pf).max() < 1e-10
    # duality: (Π f)ᵀ v = fᵀ (Πᵀ v)
    assert pf @ v[:, 0] == pytest.approx(f @ pv[:, 0], rel=1e-10)


def test_eigs_match_dense_pencil(model_factory):
    sys = model_factory(300.0).sys
    Abig = sp.bmat([[sys.A, sys.G], [sys.G.T, None]]).toarray()
    Mbig = sp.block_diag([sys.M, sp.csr_matrix((sys.n_p, sys.n_p))]).toarray()
    lam_dense = sla.eig(Abig, Mbig, right=False)
    lam_dense = lam_dense[np.isfinite(lam_dense) & (np.abs(lam_dense) < 1e8)]
    assert lam_dense.size == sys.nstates  # n_v - n_p finite eigenvalues
    for sigma in (0.0, 0.5 + 3j):
        lam = sys.eigs(k=8, sigma=sigma)
        # each is an eigenvalue, and no farther from sigma than the 8th nearest (a conjugate pair
        # may straddle the 8th place, so the set itself is not compared)
        eighth = np.sort(np.abs(lam_dense - sigma))[7]
        for z in lam:
            assert np.min(np.abs(lam_dense - z)) < 1e-8 * max(1, abs(z)), (sigma, z)
            assert abs(z - sigma) <= eighth * (1 + 1e-8), (sigma, z)


def test_statespace_projection(model_factory):
    sys = model_factory(300.0).sys
    ss = sys.to_statespace()
    T = ss.basis
    assert ss.nstates == sys.nstates
    np.testing.assert_allclose(T.T @ sys.M @ T, np.eye(sys.nstates), atol=1e-10)
    assert np.abs(sys.G.T @ T).max() < 1e-10
    lam = np.linalg.eigvals(ss.A)
    top = lam[np.argmax(lam.real)]
    assert top.real == pytest.approx(sys.eigs(k=4, sigma=0.5 + 3j)[0].real, rel=1e-8)
    with pytest.raises(ControlDimension, match="max_states"):
        sys.to_statespace(max_states=10)


def _small():
    rng = np.random.default_rng(0)
    n_v, n_p = 12, 4
    M = sp.eye(n_v) * 2
    A = sp.csr_matrix(rng.standard_normal((n_v, n_v)))
    G = sp.csr_matrix(rng.standard_normal((n_v, n_p)))
    B = rng.standard_normal((n_v, 2))
    C = rng.standard_normal((3, n_v))
    return M, A, G, B, C


def test_bad_input_is_named():
    M, A, G, B, C = _small()
    with pytest.raises(ControlDimension, match="A must"):
        DescriptorSystem(M, A[:5], G, B, C)
    with pytest.raises(ControlDimension, match="B must"):
        DescriptorSystem(M, A, G, B[:5], C)
    with pytest.raises(ControlDimension, match="C must"):
        DescriptorSystem(M, A, G, B, C[:, :5])
    with pytest.raises(ControlDimension, match="G must"):
        DescriptorSystem(M, A, G[:5], B, C)
    Bn = B.copy()
    Bn[0, 0] = np.nan
    with pytest.raises(ControlArgument, match="B has non-finite"):
        DescriptorSystem(M, A, G, Bn, C)
    An = A.toarray()
    An[1, 1] = np.inf
    with pytest.raises(ControlArgument, match="A has non-finite"):
        DescriptorSystem(M, An, G, B, C)
    Mn = M.toarray()
    Mn[0, 1] = 0.5
    with pytest.raises(ControlArgument, match="M must be symmetric"):
        DescriptorSystem(Mn, A, G, B, C)
    Gd = G.toarray()
    Gd[:, 1] = Gd[:, 0]
    with pytest.raises(ControlArgument, match="full column rank"):
        DescriptorSystem(M, A, Gd, B, C)


def test_matrix_market_round_trip_is_exact(model_factory, tmp_path):
    sys = model_factory(300.0).sys
    save_mtx(sys, tmp_path / "vk_")
    back = load_mtx(tmp_path / "vk_")
    for name in "MAG":
        assert abs(getattr(back, name) - getattr(sys, name)).max() == 0.0
    assert np.array_equal(back.B, sys.B) and np.array_equal(back.C, sys.C)
    K = np.random.default_rng(3).standard_normal((2, sys.n_v))
    save_feedback(K, tmp_path / "K.mtx")
    assert np.array_equal(load_feedback(tmp_path / "K.mtx"), K)
    save_npz(sys, tmp_path / "vk.npz")
    back = load_npz(tmp_path / "vk.npz")
    assert abs(back.A - sys.A).max() == 0.0 and np.array_equal(back.B, sys.B)
    # without its search shifts the level-1 model's K0 search missed the shedding pair at Re 500
    assert back.search_shifts == sys.search_shifts and len(sys.search_shifts) > 0
    assert load_npz(tmp_path / "vk.npz", search_shifts=()).search_shifts == ()


def test_missing_matrix_market_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="M not found"):
        load_mtx(tmp_path / "nothing_")


def test_foreign_layout_sparse_B_loads(tmp_path):
    import scipy.io

    M, A, G, B, C = _small()
    for name, mat in zip("MAGBC", (M, A, G, sp.csr_matrix(B), sp.csr_matrix(C)), strict=True):
        scipy.io.mmwrite(str(tmp_path / f"x{name}.mtx"), mat)
    sys = load_mtx(tmp_path / "x")
    assert sys.B.shape == (12, 2) and isinstance(sys.B, np.ndarray)
