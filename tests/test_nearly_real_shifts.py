"""A complex shift pair next to the real axis: RADI's residual recurrence must stay the residual of its factor."""

import numpy as np

from descriptorlqr.equations.shifts import NEARLY_REAL, normalize_shifts
from descriptorlqr.synthetic import random_index2

#: Shifts with the pair −3000 ± 1.3i (|Im| / |z| = 4.3e-4).  Taken as a complex pair, RADI's
#: recurrence said 4.8e-11 on this system while the residual of its factor was 6.3e-9.
SHIFTS = np.array([-3000 + 1.3j, -3000 - 1.3j, -0.5, -1 + 2j, -1 - 2j, -4.0, -20.0, -0.1 + 4j, -0.1 - 4j])


def test_nearly_real_pair_becomes_one_real_shift():
    p = normalize_shifts(SHIFTS)
    assert p[0] == -3000.0 and p[1] != -3000.0  # one real shift, the partner dropped
    assert np.all((p.imag == 0) | (np.abs(p.imag) > NEARLY_REAL * np.abs(p)))


def test_radi_recurrence_matches_certificate_with_a_nearly_real_pair():
    sys = random_index2(300, 40, unstable=[0.3, 0.2 + 2j], seed=1)
    h = sys.lqr(lam=1.0, method="radi", shifts=SHIFTS, tol=1e-10, progress=False).history
    recurrence = h.steps[0]["radi_residuals"][-1]
    assert h.converged and h.certified_residual <= 1e-10
    assert h.certified_residual <= 1.5 * recurrence
