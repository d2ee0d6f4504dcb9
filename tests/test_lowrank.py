"""Making a low-rank factor M-orthonormal: ``Z Zᵀ = Q X̃ Qᵀ`` with ``Qᵀ M Q = I``."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from descriptorlqr.linalg.lowrank import compress_factor, extend_basis


def _mass(n, rng):
    B = sp.random(n, n, density=0.02, random_state=rng)
    return (B @ B.T + n * sp.eye(n)).tocsr() / n


def test_compress_factor_keeps_z_zt_in_column_blocks():
    rng = np.random.default_rng(7)
    n, rank = 400, 37
    M = _mass(n, rng)
    base = rng.standard_normal((n, rank)) * np.logspace(0, -6, rank)
    # 700 columns of rank 37, as column blocks of different widths (an iteration's factor)
    Z = base @ rng.standard_normal((rank, 700))
    blocks = [Z[:, :9], Z[:, 9:300], Z[:, 300:301], Z[:, 301:]]
    Q, Xs = compress_factor(blocks, M, chunk=64)
    r = Q.shape[1]  # rank 37 and directions of rounding size (nothing is dropped for being small)
    assert rank <= r <= rank + 8 and Q.flags.c_contiguous
    assert np.linalg.norm(Q.T @ (M @ Q) - np.eye(r)) <= 1e-12
    X = Z @ Z.T
    assert np.linalg.norm(Q @ Xs @ Q.T - X) <= 1e-13 * np.linalg.norm(X)


def test_extend_basis_splits_v_along_the_basis_and_new_directions():
    rng = np.random.default_rng(8)
    n = 300
    M = _mass(n, rng)
    Q, _ = compress_factor(rng.standard_normal((n, 20)), M)
    V = np.hstack([Q @ rng.standard_normal((20, 5)), rng.standard_normal((n, 70))])
    Q2, C, S = extend_basis(Q, V, M, block=16)
    assert 70 <= Q2.shape[1] <= 75  # the first five columns lie in span Q (up to rounding)
    W = np.hstack([Q, Q2])
    assert np.linalg.norm(W.T @ (M @ W) - np.eye(W.shape[1])) <= 1e-12
    assert np.abs(S[:, :5]).max() <= 1e-13 * np.abs(V[:, :5]).max()  # their new parts are rounding
    assert np.linalg.norm(Q @ C + Q2 @ S - V) <= 1e-12 * np.linalg.norm(V)


def test_extend_basis_last_pass_where_a_block_needs_it_and_the_mass_products():
    rng = np.random.default_rng(9)
    n = 300
    M = _mass(n, rng)
    Q, _ = compress_factor(rng.standard_normal((n, 20)), M)
    # pairs of columns whose remainders against Q nearly coincide (1e-10 apart): within the block
    # the second one's direction is normalised from 1e-10 of its size, and without the last pass
    # it is orthogonal to Q only to 5e-6; plain random columns skip that pass
    R = rng.standard_normal((n, 8))
    first = R + Q @ rng.standard_normal((20, 8))
    second = R + 1e-10 * rng.standard_normal((n, 8)) + Q @ rng.standard_normal((20, 8))
    V = np.hstack([first, second, rng.standard_normal((n, 32))])
    Q2, C, S, MQ2 = extend_basis(Q, V, M, block=16, MQ=M @ Q, with_mass=True)
    assert Q2.shape[1] == 48
    W = np.hstack([Q, Q2])
    assert np.linalg.norm(W.T @ (M @ W) - np.eye(W.shape[1])) <= 1e-12
    assert np.linalg.norm(Q @ C + Q2 @ S - V) <= 1e-12 * np.linalg.norm(V)
    assert np.linalg.norm(MQ2 - M @ Q2) <= 1e-13 * np.linalg.norm(MQ2)


def test_extend_basis_takes_the_basis_as_blocks():
    rng = np.random.default_rng(10)
    n = 300
    M = _mass(n, rng)
    Q, _ = compress_factor(rng.standard_normal((n, 20)), M)
    Q2, _, _ = extend_basis(Q, rng.standard_normal((n, 15)), M)
    V = np.hstack([np.hstack([Q, Q2]) @ rng.standard_normal((35, 4)), rng.standard_normal((n, 6))])
    stacked = extend_basis(np.hstack([Q, Q2]), V, M, block=4)
    Q3, C, S = extend_basis([Q, Q2], V, M, block=4, MQ=[M @ Q, M @ Q2])
    assert 6 <= Q3.shape[1] <= 10 and C.shape == (35, 10)  # the first four lie in the span (up to rounding)
    assert np.abs(S[:, :4]).max() <= 1e-13 * np.abs(V[:, :4]).max()
    W = np.hstack([Q, Q2, Q3])
    assert np.linalg.norm(W.T @ (M @ W) - np.eye(W.shape[1])) <= 1e-12
    assert np.linalg.norm(np.hstack([Q, Q2]) @ C + Q3 @ S - V) <= 1e-12 * np.linalg.norm(V)
    assert np.linalg.norm(C - stacked[1]) <= 1e-12 * np.linalg.norm(C)  # the same split as the stacked basis

