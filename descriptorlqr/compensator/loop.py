"""The linear closed loop of a plant and a compensator as one descriptor system, and its finite spectrum.

The plant ``M_p x' = A_p x + G_p p + B_p u``, ``y = C_p x + D_p u`` and a compensator that removes
its own feedthrough guess ``D_c u`` from ``y`` close a loop whose state is ``(x, s)``: the
compensator's state ``s`` is a velocity field ``x̂`` (full order, on its own system's mesh) or a
vector ``ξ`` (reduced).  The loop's matrix is a block diagonal plus a low-rank part,

    F = diag(A_p, A_c) − B₂ K₂,

with ``A_c`` the compensator's system matrix (full order) or ``Ar`` (reduced), so that the sparse
searches of the closed-loop check (:func:`~descriptorlqr.spectrum.closed_loop_spectrum`) see it
through the Sherman–Morrison–Woodbury solves of ``diag(A_p, A_c)``, and small loops are analysed
densely.  With ``ΔD = D_p − D_c``:

* full order (``u = −K x̂``): ``B₂ = [[B_p, 0], [B_c, L]]``, ``K₂ = [[0, K], [−C_p, C_c + ΔD K]]``;
* reduced (``u = Cr ξ``, ``ξ' = Ar ξ + Br (y − D_c u)``): ``B₂ = [[B_p, 0], [0, Br]]``,
  ``K₂ = [[0, −Cr], [−C_p, −ΔD Cr]]``.

For the compensator's own plant (full order) the spectrum is that of ``A − BK`` and ``A − LC``
(the separation principle); for another plant — another Reynolds number, a finer mesh, a reduced
compensator — it is what decides whether the loop is stable.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..spectrum import ClosedLoopSpectrum, closed_loop_spectrum
from .dense_loop import check_sizes

__all__ = ["loop_system", "loop_spectrum"]


def loop_system(plant, compensator):
    """``(S, K₂)``: the open system ``(diag(M_p, E_c), diag(A_p, A_c), G₂, B₂)`` and the gain closing the loop.

    Parameters
    ----------
    plant : DescriptorSystem
        The plant; its outputs feed the compensator, its inputs take the compensator's control.
    compensator : LQGCompensator or ReducedCompensator
        The compensator (its ``D`` is the feedthrough it removes).

    Returns
    -------
    S : DescriptorSystem
        Velocity ``(x, s)``, pressure ``(p, p_c)`` (no ``p_c`` for a reduced compensator), input
        matrix ``B₂``, the plant's outputs; the plant's search shifts.
    K2 : ndarray, (n_r + n_a, n_v + n_s)
        The loop is ``S.feedback(K2)``: its system matrix ``diag(A_p, A_c) − B₂ K₂``.

    Raises
    ------
    ControlDimension
        If the plant's numbers of inputs and outputs are not the compensator's.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> from descriptorlqr.compensator import lqg
    >>> sys = random_ode(12, unstable=[0.3], seed=0)
    >>> S, K2 = loop_system(sys, lqg(sys, lam=1.0, rv=0.1))
    >>> S.n_v, K2.shape
    (24, (5, 24))
    """
    from ..system import DescriptorSystem  # system.py imports this package (lqg is a method of a system)

    full = hasattr(compensator, "sys")
    n_r, n_a = compensator.D.shape[1], compensator.D.shape[0]
    check_sizes(plant, n_r, n_a)
    dD = plant.D - compensator.D
    if full:
        c = compensator.sys
        E, A, G = c.M, c.A, c.G
        B2 = np.block([[plant.B, np.zeros((plant.n_v, n_a))], [c.B, compensator.L]])
        K2 = np.block([[np.zeros((n_r, plant.n_v)), compensator.K],
                       [-plant.C, c.C + dD @ compensator.K]])
        update = c.lowrank_update
    else:
        r = compensator.order
        E, A, G = sp.identity(r, format="csr"), sp.csr_matrix(compensator.Ar), sp.csr_matrix((r, 0))
        B2 = np.block([[plant.B, np.zeros((plant.n_v, n_a))], [np.zeros((r, n_r)), compensator.Br]])
        K2 = np.block([[np.zeros((n_r, plant.n_v)), -compensator.Cr], [-plant.C, -dD @ compensator.Cr]])
        update = None
    n_s = E.shape[0]
    # a closed loop's own low-rank part (a plant or compensator system made by feedback) joins B₂ K₂
    for at, part in ((0, plant.lowrank_update), (plant.n_v, update)):
        if part is not None:
            U, V = part
            size = U.shape[0]
            Ufull = np.zeros((plant.n_v + n_s, U.shape[1]))
            Vfull = np.zeros((plant.n_v + n_s, U.shape[1]))
            Ufull[at:at + size], Vfull[at:at + size] = U, V
            B2, K2 = np.hstack([B2, Ufull]), np.vstack([K2, Vfull.T])
    S = DescriptorSystem(sp.block_diag([plant.M, E], format="csr"),
                         sp.block_diag([plant.A, A], format="csr"),
                         sp.block_diag([plant.G, G], format="csr"),
                         B2, np.hstack([np.asarray(plant.C), np.zeros((n_a, n_s))]),
                         check_rank=False, search_shifts=plant.search_shifts)
    return S, K2


def loop_spectrum(plant, compensator, *, shifts=()) -> ClosedLoopSpectrum:
    """Finite eigenvalues of the linear loop of ``plant`` and ``compensator``: all (small) or the rightmost.

    The loop of :func:`loop_system` through :func:`~descriptorlqr.spectrum.closed_loop_spectrum`:
    every eigenvalue of the projected loop when it has at most
    :data:`~descriptorlqr.spectrum.DENSE_EIG_MAX_STATES` states, else the sparse searches near the
    origin, the plant's search shifts and ``shifts``, and the rightmost-eigenvalue search, an
    unstable Ritz value kept only where inverse iteration confirms it.

    Parameters
    ----------
    plant : DescriptorSystem
        The plant.
    compensator : LQGCompensator or ReducedCompensator
        The compensator.
    shifts : sequence of complex
        Further shifts of the search (large loops).

    Returns
    -------
    ClosedLoopSpectrum
        ``eigenvalues`` by decreasing real part, ``unstable`` (empty for a stable loop), ``method``.

    Raises
    ------
    ControlDimension
        If the plant's numbers of inputs and outputs are not the compensator's.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> from descriptorlqr.compensator import lqg
    >>> sys = random_ode(12, unstable=[0.3], seed=0)
    >>> spec = loop_spectrum(sys, lqg(sys, lam=1.0, rv=0.1))
    >>> spec.eigenvalues.size, spec.unstable.size, spec.method
    (24, 0, 'dense')
    """
    S, K2 = loop_system(plant, compensator)
    return closed_loop_spectrum(S, K2, shifts=(*plant.search_shifts, *np.atleast_1d(shifts)))
