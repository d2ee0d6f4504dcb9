"""The sparse full-column-rank check of G against dense singular values."""

import numpy as np
import pytest
import scipy.sparse as sp

from descriptorlqr import synthetic
from descriptorlqr.linalg.rank import RANK_GAP, column_rank_gap


@pytest.mark.parametrize("seed", range(4))
def test_the_gap_is_within_a_small_factor_of_the_singular_value_ratio(seed):
    G = synthetic.random_index2(60, 12, seed=seed).G
    s = np.linalg.svd(G.toarray(), compute_uv=False)
    ratio = s.min() / s.max()
    assert ratio / 10 <= column_rank_gap(G) <= ratio * 1.001


def test_deficient_and_nearly_deficient_columns_are_found():
    rng = np.random.default_rng(0)
    G = sp.random(80, 10, density=0.3, random_state=1, format="csr") + sp.eye(80, 10)
    assert column_rank_gap(G) > RANK_GAP
    twice = sp.hstack([G, G[:, :1] - 2 * G[:, 3:4]]).tocsr()  # an exact combination
    zero = sp.hstack([G, sp.csr_matrix((80, 1))]).tocsr()
    U, s, Vt = np.linalg.svd(G.toarray(), full_matrices=False)
    s[-1] = 1e-9 * s[0]  # full rank in exact arithmetic, deficient to the saddle-point solves
    near = sp.csr_matrix(U @ np.diag(s) @ Vt)
    for deficient in (twice, zero, near):
        assert column_rank_gap(deficient) < RANK_GAP
    assert column_rank_gap(sp.csr_matrix(rng.standard_normal((5, 5)))) > RANK_GAP
