"""Finite eigenvalues of the index-2 pencil: searches, complete unstable sets, closed-loop spectra.

The pencil ``([[A, G], [Gᵀ, 0]], [[M, 0], [0, 0]])`` has ``n_v − n_p`` finite and ``2 n_p``
infinite eigenvalues.  Shift-and-invert with the velocity-space operator

    x ↦ velocity part of [[A − σM, G], [Gᵀ, 0]]⁻¹ [M x; 0]

maps the finite eigenvalue ``λ`` to ``1/(λ − σ)`` and the infinite ones to ``0``.  Its range
is ``ker Gᵀ`` and it vanishes on ``range(M⁻¹G)``, so the eigenvalue ``0`` is semisimple and
ARPACK never returns spurious eigenvalues from the infinite part.

Systems with at most :data:`DENSE_EIG_MAX_STATES` states (``n_v − n_p``) are analysed densely
on the projected model, which gives every finite eigenvalue.  Larger ones are searched: near
the origin, the system's own ``search_shifts`` (a flow model knows where its shedding modes are)
and the caller's — all of them in one rational Krylov space with these shifts as poles
(:mod:`~descriptorlqr.rational_krylov`; ARPACK shift-and-invert where that does not settle),
each shift's search widened while the farthest eigenvalue it found is still unstable — and by a
rightmost-eigenvalue search on the operator ``Πᵀ M⁻¹ A`` itself, which finds unstable
eigenvalues far out in the right half-plane.

Where ``A`` is singular (an integrator), the search at the origin moves next to it
(:func:`origin`).

The open-loop search for ``K0`` and the closed-loop certificate use the same searches with the
same safeguards (singular shifts moved, inverse-iteration polish, duplicates merged), so both
live here.
"""

from __future__ import annotations

import logging
import numbers
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from .errors import ControlArgument, ConvergenceError, SolverError
from .linalg.threads import openblas_all_threads, openblas_single_thread
from .operators import feedback_update, real_pole
from .rational_krylov import RIGHTMOST_STEPS, pole_groups, rational_search
from .validation import checked_arguments, complex_points, flag, positive, positive_integer

__all__ = ["finite_eigs", "unstable_eigenpairs", "find_unstable", "analysed_densely", "refuse_search_options",
           "eigs_near", "check_shifts", "closed_loop_spectrum", "closed_loop_unstable", "ClosedLoopSpectrum",
           "DENSE_EIG_MAX_STATES", "CLOSED_LOOP_COUNT", "AXIS_BAND", "axis_band", "UnstableSubspace",
           "unstable_subspace", "search_band", "origin", "rightmost_eigs", "real_where_rounding"]

log = logging.getLogger(__name__)

#: Systems with at most this many states are analysed densely (all finite eigenvalues of the
#: projected model), where a dense eigenvalue problem is cheap (``docs/benchmarks.md``, "K0 and
#: the eigenvalue searches"); the level-0 flow model (893 states) is analysed densely, the
#: larger levels are searched.
DENSE_EIG_MAX_STATES = 1000
#: Closed-loop eigenvalues returned by the large-scale solvers (the rightmost found); small
#: systems return all of them.
CLOSED_LOOP_COUNT = 10
#: Shifts of the closed-loop check after a Riccati solve when no ADI shifts are at hand.
CHECK_SHIFTS = (0.0,)
#: Unstable eigenvalues per shift-and-invert search to begin with (doubled while the farthest
#: one found is still unstable).
SEARCH_COUNT = 12
#: Rightmost eigenvalues sought by the search on ``Πᵀ M⁻¹ A``, its Krylov dimension and its
#: restarts at most: it is cheap (solves with the mass matrix only, at most about 280) and
#: converges where the unstable eigenvalues are extreme in the spectrum (a larger Krylov
#: dimension there saves restarts); on the stiff flow operators it does not converge, and it stops.
DETECTOR_COUNT, DETECTOR_NCV, DETECTOR_RESTARTS = 6, 60, 4
#: Eigenvalues of a system analysed densely whose real part is above ``−AXIS_BAND · ρ`` (``ρ`` the
#: spectral radius) are not stable: on the imaginary axis in double precision, as an
#: integrator's 0 or an undamped oscillator's ``±iω``.  A ``K0`` moves them with the unstable ones.
AXIS_BAND = 1e-8
#: ARPACK's Krylov dimension per wanted eigenvalue: ``5k`` takes fewer solves than ``2k + 1`` for
#: the same unstable pairs, and a solve costs far more than ARPACK's dense work on ``n x ncv``.
NCV_PER_EIGENVALUE = 5
#: Complex ADI shifts (pairs) nearest 0 that the closed-loop check takes as poles besides the
#: real one: on a flow read from files without search shifts (level 1, Re 300) the two nearest
#: pairs settle the check in about 100 solve calls where the nearest alone took 490
#: (``docs/benchmarks.md``, "The closed-loop check").
CHECK_COMPLEX_SHIFTS = 2
#: Steps of the infinite pole (the rightmost-eigenvalue search) in the first search for ``K0``: the
#: rightmost Ritz values of the stable heat and Stokes systems of ``benchmarks/work_around_solve.py``
#: converge in 28 and 33; where they have not converged by then (a stiff flow), ARPACK's rightmost
#: search with restarts runs after the shifts found nothing.
K0_RIGHTMOST_STEPS = 40


def check_shifts(adi_shifts) -> tuple:
    """Closed-loop check shifts ``σ = −p`` from the ADI shifts ``p`` nearest 0.

    The real one nearest 0 and the :data:`CHECK_COMPLEX_SHIFTS` complex ones.  The transposed
    solves at ``q = −σ = p`` are the factorisations the iteration cached, and the mirrored small
    shifts lie next to the imaginary axis, where a closed-loop eigenvalue would first cross, and
    near the closed-loop eigenvalues the feedback moved (RADI's shifts come from the projected
    Hamiltonian).  Falls back to :data:`CHECK_SHIFTS`.
    """
    p = np.asarray(adi_shifts, dtype=complex)
    real, cplx = p[p.imag == 0], p[p.imag > 0]
    picks = [real[np.argmin(np.abs(real))]] if real.size else []
    picks += list(cplx[np.argsort(np.abs(cplx), kind="stable")[:CHECK_COMPLEX_SHIFTS]])
    return tuple(-complex(x) for x in picks) if picks else CHECK_SHIFTS


def _operator(sys, sigma: complex, K, transpose: bool, tol: float):
    q = -complex(sigma)
    q = q.real if q.imag == 0 else q
    dtype = np.complex128 if isinstance(q, complex) else np.float64
    n = sys.n_v
    refine_tol = max(sys.operator.refine_tol, 1e-2 * tol)  # solves two digits below the ARPACK tolerance
    update = feedback_update(K, sys.B, transpose)

    def matvec(x):
        x = np.asarray(x).reshape(n)
        return sys.operator.solve(q, sys.operator.apply_M(x), transpose=transpose, update=update,
                                  refine_tol=refine_tol)

    return spla.LinearOperator((n, n), matvec=matvec, dtype=dtype)


@checked_arguments
def finite_eigs(sys, k: int = 10, sigma: complex = 0.0, *, K: np.ndarray | None = None,
                vectors: bool = False, transpose: bool = False, tol: float = 1e-12, seed: int = 0):
    """``k`` finite eigenvalues of the (closed-loop) pencil nearest ``sigma``.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    k : int
        Number of eigenvalues (``1 <= k < n_v − n_p − 1``); for a real ``sigma`` one more where
        the ``k``-th nearest is complex and its conjugate the ``(k+1)``-th (pairs stay whole).
    sigma : complex
        Shift; eigenvalues nearest to it are returned (not the rightmost ones: see
        :meth:`~descriptorlqr.system.DescriptorSystem.poles`).
    K : ndarray, optional
        Feedback ``(n_r, n_v)``: eigenvalues of the closed-loop pencil with ``A − BK``.
    vectors : bool
        Also return the velocity parts of the right eigenvectors (columns, in ``ker Gᵀ``).
    transpose : bool
        Use the transposed pencil (``Aᵀ − KᵀBᵀ``); its right eigenvectors are the conjugated
        left eigenvectors of the original pencil.
    tol : float
        ARPACK tolerance.
    seed : int
        Seed of the (deterministic) ARPACK starting vector.

    Returns
    -------
    lam : ndarray
        Eigenvalues sorted by decreasing real part; real ones (imaginary part at rounding level)
        have imaginary part exactly 0.
    V : ndarray, optional
        Eigenvectors, if ``vectors``.

    Raises
    ------
    ControlArgument
        If ``k`` is out of range, ``K`` has the wrong shape, or an argument is unknown.
    SolverError
        If ``A − σM`` (or ``A − BK − σM``) is singular on ``ker Gᵀ``: ``sigma`` is an eigenvalue.
    ConvergenceError
        If ARPACK does not converge (``.history['converged']`` holds what it found).

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> lam = finite_eigs(random_ode(30, unstable=[0.4, 0.1 + 2j], seed=1), k=1, sigma=2j)
    >>> np.round(lam, 6)
    array([0.1+2.j])
    """
    n_fin = sys.nstates
    if isinstance(sigma, bool) or not isinstance(sigma, numbers.Number) or not np.isfinite(complex(sigma)):
        raise ControlArgument(f"sigma must be a finite complex number, got {sigma!r}")
    if not 1 <= k < n_fin - 1:
        raise ControlArgument(f"k must satisfy 1 <= k < n_v - n_p - 1 = {n_fin - 1}, got {k}")
    if K is not None:
        K = np.asarray(K, dtype=float)
        if K.shape != (sys.ninputs, sys.n_v):
            raise ControlArgument(f"K must have shape {(sys.ninputs, sys.n_v)}, got {K.shape}")
    op = _operator(sys, sigma, K, transpose, tol)
    rng = np.random.default_rng(seed)
    v0 = sys.operator.solve_mass(sys.operator.apply_M(rng.standard_normal(sys.n_v))).astype(op.dtype)
    ncv = max(k + 2, min(n_fin - 1, max(NCV_PER_EIGENVALUE * k, 20)))  # ARPACK needs k + 1 < ncv <= n
    try:
        with openblas_single_thread():
            mu, V = spla.eigs(op, k=k, which="LM", v0=v0, ncv=ncv, tol=tol)
    except spla.ArpackNoConvergence as exc:
        raise ConvergenceError(
            f"ARPACK did not converge for {k} eigenvalues near sigma={sigma}: {len(exc.eigenvalues)} converged",
            history={"converged": exc.eigenvalues},
        ) from None
    keep = np.abs(mu) > 1e-14 * np.abs(mu).max()
    lam = complex(sigma) + 1.0 / mu[keep]
    V = V[:, keep]
    # the pencil is real: an imaginary part at rounding level (a complex shift leaves one) is none
    lam = real_where_rounding(lam)
    if complex(sigma).imag == 0:  # a real shift is as near to λ̄ as to λ: give the pair ARPACK's count cut
        missing = [i for i, z in enumerate(lam)
                   if z.imag != 0 and not np.any(np.abs(lam - np.conj(z)) <= 1e-8 * max(1.0, abs(z)))]
        lam = np.concatenate([lam, np.conj(lam[missing])])
        V = np.hstack([V, np.conj(V[:, missing])])
    order = np.lexsort((-lam.imag, -lam.real))
    lam, V = lam[order], V[:, order]
    return (lam, V) if vectors else lam


def eigs_near(sys, shifts=None, k: int = 12, *, K: np.ndarray | None = None,
              tol: float = 1e-10, transpose: bool = False) -> np.ndarray:
    """Finite eigenvalues nearest each shift (conjugates added), without duplicates.

    ``shifts`` defaults to the system's ``search_shifts`` (the origin if it has none).
    ``transpose=True`` works on the transposed pencil (same eigenvalues), whose shifted
    factorisations are the ones the Riccati iterations cache.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_index2
    >>> lam = eigs_near(random_index2(60, 10, unstable=[0.5]), shifts=[0.0], k=4)
    """
    shifts = (sys.search_shifts or (0.0,)) if shifts is None else shifts
    k = min(k, sys.nstates - 3)
    lams = []
    for s in shifts:
        lam = finite_eigs(sys, k=k, sigma=s, K=K, tol=tol, transpose=transpose)
        lams.append(lam)
        if complex(s).imag != 0:
            lams.append(lam.conj())
    lam = np.concatenate(lams)
    lam, _ = _unique(lam, np.zeros((1, lam.size)), rtol=1e-6)
    return lam


def analysed_densely(sys) -> bool:
    """Whether ``sys`` is analysed densely (at most :data:`DENSE_EIG_MAX_STATES` states): every eigenvalue at once.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> analysed_densely(random_ode(20, seed=0))
    True
    """
    return sys.nstates <= DENSE_EIG_MAX_STATES


def refuse_search_options(sys, **given) -> None:
    """Refuse options of the large-scale searches (those not ``None`` or empty) for a system analysed densely.

    Such a system's eigenvalues are all computed at once, so search shifts, search counts and
    tolerances would be ignored: a clear error says so instead.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> refuse_search_options(random_ode(20, seed=0), search_shifts=(2j,))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    descriptorlqr.errors.ControlArgument: search_shifts guides the eigenvalue searches of systems with more than ...
    """
    if not analysed_densely(sys):
        return
    named = [name for name, value in given.items() if value is not None and not (np.ndim(value) and not np.size(value))]
    if named:
        which = ", ".join(named)
        raise ControlArgument(f"{which} guide{'s' if len(named) == 1 else ''} the eigenvalue searches of systems with "
                              f"more than {DENSE_EIG_MAX_STATES} states; this one's {sys.nstates} states are analysed "
                              f"densely, which finds every eigenvalue: leave {which} out")


@checked_arguments
def unstable_eigenpairs(sys, *, search_shifts=(), k: int | None = None, tol: float | None = None,
                        detector: bool | None = None):
    """All finite eigenvalues that are not stable, with right and left eigenvectors.

    Small systems (at most :data:`DENSE_EIG_MAX_STATES` states) are analysed densely on the
    projected model: the set is complete, and it includes the eigenvalues on the imaginary axis
    (real part above ``−``:func:`axis_band`: an integrator's 0, an undamped oscillator's ``±iω``).
    Larger ones are searched (see the module docstring)
    at the origin, the system's ``search_shifts`` and ``search_shifts``; each shift gets its
    ``k`` nearest eigenvalues (residual tolerance ``tol``), twice as many while the farthest of
    them is unstable, and every unstable eigenpair is polished by inverse iteration next to the
    eigenvalue (one factorisation per side), which gives eigenvectors to working accuracy for a
    fraction of the solves a tight ``tol`` costs.  Whether the set is complete is checked on the
    closed loop by :func:`~descriptorlqr.equations.bernoulli.bernoulli`.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    search_shifts : sequence of complex
        Where to search besides the origin and ``sys.search_shifts``.  This and the next three
        are options of the searches: a system analysed densely (:func:`analysed_densely`)
        refuses them.
    k : int, optional
        Eigenvalues per search to begin with (default :data:`SEARCH_COUNT`).
    tol : float, optional
        ARPACK tolerance of the searches (default 1e-8).
    detector : bool, optional
        Also run :func:`rightmost_search` on the open loop (default ``True``).
        :func:`~descriptorlqr.equations.bernoulli.bernoulli` runs it on the closed loop with
        ``K0`` instead, where it sees the same unstable eigenvalues that the searches missed.

    Returns
    -------
    lam : ndarray
        Eigenvalues (two-sided Rayleigh quotients), conjugate pairs adjacent.
    H, W : ndarray
        Right and left eigenvectors (velocity parts, in ``ker Gᵀ``), ``Wᴴ A = Λ Wᴴ M`` on
        ``ker Gᵀ``, scaled so that ``diag(Wᴴ M H) = 1``; column ``i`` belongs to ``lam[i]``.

    Raises
    ------
    ControlArgument
        If an argument is unknown or invalid, or a search option is given for a system analysed densely.
    ConvergenceError
        If the left and right eigenvectors of an unstable eigenvalue are M-orthogonal (a
        defective eigenvalue), or an ARPACK search does not converge.
    SolverError
        If a search shift stays singular after it has been moved three times.

    Warns
    -----
    RuntimeWarning
        For a searched system without any search shifts (its own or the caller's): the set is
        then complete only near the origin and among the rightmost eigenvalues.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> lam, H, W = unstable_eigenpairs(random_ode(30, unstable=[0.4, 0.1 + 2j], seed=1))
    >>> np.round(lam, 6)
    array([0.4+0.j, 0.1+2.j, 0.1-2.j])
    """
    search_shifts = complex_points("search_shifts", search_shifts)
    refuse_search_options(sys, search_shifts=search_shifts, k=k, tol=tol, detector=detector)
    k = SEARCH_COUNT if k is None else positive_integer("k", k)
    tol = 1e-8 if tol is None else positive("tol", tol, below_one=True)
    detector = True if detector is None else flag("detector", detector)
    found = find_unstable(sys, search_shifts=search_shifts, k=k, tol=tol, detector=detector)
    if not analysed_densely(sys) and not sys.search_shifts and not search_shifts:
        warnings.warn(f"{sys.nstates} states were searched near the origin and for the rightmost eigenvalues only "
                      f"(the system has no search_shifts), and {found[0].size} unstable eigenvalue(s) found: one "
                      "elsewhere (a shedding mode's ±iω next to the axis) can be missed. Pass search_shifts where "
                      "instabilities may be, or check a feedback's closed loop (lqr does)", RuntimeWarning,
                      stacklevel=2)
    return found


def find_unstable(sys, *, search_shifts=(), k: int = SEARCH_COUNT, tol: float = 1e-8, detector: bool = True,
                  rightmost_pole: bool = False):
    """:func:`unstable_eigenpairs` without its argument checks (for the solvers, which checked theirs).

    ``rightmost_pole``: the rightmost-eigenvalue search is the infinite pole of the same rational
    space (:func:`_searches`), and the return has a fourth entry, whether its rightmost Ritz
    values converged.
    """
    if analysed_densely(sys):
        return (*_dense_unstable(sys), True) if rightmost_pole else _dense_unstable(sys)
    lams, Hs, dists = [], [], []
    shifts = _search_shifts(sys, search_shifts)
    if rightmost_pole:
        # a closed-loop search follows (K0's rounds, or the check of RADI's result): no re-check
        searches, (far, Vfar), settled = _searches(sys, shifts, k, tol, widen=True, verify="unstable",
                                                   rightmost=DETECTOR_COUNT, rightmost_until_unstable=True,
                                                   rightmost_steps=K0_RIGHTMOST_STEPS, recheck=False)
        lams.append(far)
        Hs.append(Vfar)
        dists.append(np.full(far.size, np.inf))
    else:
        searches = _searches(sys, shifts, k, tol, widen=True, verify="unstable")
    # the closed-loop rounds of K0 and the final closed-loop check stand behind this search
    for s, lam, V in searches:
        for li, vi in ((lam, V), (lam.conj(), V.conj())) if complex(s).imag != 0 else ((lam, V),):
            lams.append(li)
            Hs.append(vi)
            dists.append(np.abs(li - (s if li is lam else np.conj(s))))
    if detector:
        far, Vfar = rightmost_search(sys)
        lams.append(far)
        Hs.append(Vfar)
        dists.append(np.full(far.size, np.inf))
    lam = np.concatenate(lams)
    H = np.concatenate(Hs, axis=1)
    dist = np.concatenate(dists)
    out = polish_unstable(sys, lam, H, dist)
    return (*out, settled) if rightmost_pole else out


def closed_loop_unstable(sys, K: np.ndarray, *, search_shifts=()) -> np.ndarray:
    """Unstable eigenvalues of ``A − BK`` near the search shifts or among the rightmost, from one rational Krylov space.

    What the rounds of :func:`~descriptorlqr.equations.bernoulli.bernoulli` look for on the
    closed loop with ``K0``: the shifts are those of :func:`unstable_eigenpairs` (the origin,
    ``sys.search_shifts`` and ``search_shifts``), whose factorisations its search cached (the
    feedback enters by Sherman–Morrison–Woodbury), and the infinite pole is the
    rightmost-eigenvalue search.  On the flows, where ARPACK's rightmost search on its own never
    converges, the rightmost Ritz values of the shared space converge with those near the shifts.

    Examples
    --------
    >>> from descriptorlqr.synthetic import far_diagonal_ode
    >>> sys = far_diagonal_ode(1200)                   # +30, far from every shift
    >>> closed_loop_unstable(sys, np.zeros((2, 1200)))
    array([30.+0.j])
    """
    shifts = _search_shifts(sys, search_shifts)
    # the shifts are extra strength here: a shift the space does not settle, or all of them where
    # their factorisations do not fit the cache, is left out rather than searched by ARPACK (a
    # factorisation and a space per shift)
    near, (far, _), _ = _searches(sys, shifts, SEARCH_COUNT, 1e-8, K=K, rightmost=DETECTOR_COUNT,
                                  verify="unstable", fallback=False)
    lam = np.concatenate([far] + [z[z.real > 0] for _, z, _ in near])
    lam = np.concatenate([lam, lam.conj()])
    lam, _ = _unique(lam, np.zeros((1, lam.size)), rtol=1e-6)
    return lam


def polish_unstable(sys, lam: np.ndarray, H: np.ndarray, dist: np.ndarray | None = None):
    """The unstable ones of the eigenpairs ``(lam, H)`` without duplicates, polished, with left eigenvectors.

    Those on the imaginary axis (within :func:`search_band`) count as unstable: a ``K0`` moves them.

    Where one eigenvalue was seen from several shifts the copy nearest its shift (smallest
    ``dist``) is kept: from the far ones it agrees only to about 1e-6.
    """
    dist = np.zeros(lam.size) if dist is None else dist
    sel = lam.real >= -search_band(sys, lam)
    lam, H, dist = lam[sel], H[:, sel], dist[sel]
    order = np.argsort(dist)
    lam, H = _unique(lam[order], H[:, order], rtol=1e-4)
    lam, H = lam.astype(complex), H.astype(complex)
    W = np.zeros_like(H)
    for i, li in enumerate(lam):
        if i > 0 and abs(li - np.conj(lam[i - 1])) <= 1e-6 * abs(li):  # the conjugate eigenpair
            lam[i], H[:, i], W[:, i] = np.conj(lam[i - 1]), H[:, i - 1].conj(), W[:, i - 1].conj()
            continue
        H[:, i] = inverse_iteration(sys, li, H[:, i], None, transpose=False)
        W[:, i] = _left_eigenvector(sys, li, H[:, i], None)
        lam[i] = _rayleigh_quotient(sys, H[:, i], W[:, i], None)
    # two rough copies of one eigenvalue (further apart than the tolerance) polish to the same one
    keep = [i for i in range(lam.size) if all(abs(lam[i] - lam[j]) > 1e-8 * max(1.0, abs(lam[i])) for j in range(i))]
    return lam[keep], H[:, keep], W[:, keep]


def _search_shifts(sys, extra) -> list:
    """The origin, the system's search shifts and ``extra``, without repeats (conjugates count as one)."""
    return _unique_shifts((origin(sys), *sys.search_shifts, *np.atleast_1d(np.asarray(extra, dtype=complex))))


def origin(sys) -> float:
    """The search pole at the origin: ``0.0``, or next to it where ``A`` is singular.

    The pole is ``−q`` for the shift ``q`` of :func:`~descriptorlqr.operators.real_pole`.

    Example
    -------
    >>> from descriptorlqr.hard_systems import double_integrator
    >>> origin(double_integrator())
    0.001
    """
    return -real_pole(sys.operator) + 0.0


def _unique_shifts(shifts) -> list:
    """``shifts`` without repeats (conjugates count as one), real ones as floats."""
    out = []
    for s in shifts:
        s = complex(s)
        s = complex(s.real, abs(s.imag))
        if all(abs(s - t) > 1e-12 * max(1.0, abs(t)) for t in out):
            out.append(s)
    return [s.real if s.imag == 0 else s for s in out]


def _searches(sys, shifts, k: int, tol: float, *, K=None, transpose: bool = False, widen: bool = False,
              rightmost: int = 0, verify: str = "all", fallback: bool = True, rightmost_until_unstable: bool = False,
              rightmost_steps: int = RIGHTMOST_STEPS, recheck: bool = True):
    """``(σ, lam, V)`` per shift: its ``k`` nearest eigenpairs (``k`` widened while all are unstable, with ``widen``).

    With ``rightmost``, also the converged unstable eigenpairs of the rational space's
    rightmost-eigenvalue part (its infinite pole) and whether its ``rightmost`` Ritz values of
    largest real part converged: ``(found, (lam, V), settled)`` (ARPACK's rightmost search where
    a pair failed the recomputed residual, ``settled`` then ``False``).  ``fallback=False`` leaves
    out the shifts the rational space did not settle instead of searching them with ARPACK.

    The shifts are searched in one rational Krylov space
    (:func:`~descriptorlqr.rational_krylov.rational_search`), their poles taken in groups that the
    factorisation cache holds (:func:`~descriptorlqr.rational_krylov.pole_groups`), and with
    ARPACK (one space per shift) only where that does not settle (the solves it saves:
    ``docs/benchmarks.md``, "K0 and the eigenvalue searches").  ``σ`` is the shift used (moved
    off a singular one).
    """
    search = rational_search(sys, shifts, k, K=K, transpose=transpose, tol=tol, widen=widen, rightmost=rightmost,
                             verify=verify, groups=pole_groups(sys, shifts) or [[]],
                             rightmost_until_unstable=rightmost_until_unstable, rightmost_steps=rightmost_steps,
                             recheck=recheck)
    found, rightmost_pairs = search.found, search.rightmost
    out = []
    for s, f in zip(shifts, found, strict=True):
        if f is None and not fallback:
            continue
        if f is None:
            lam, V, s = (_widening_search(sys, s, k, tol) if widen
                         else _eigs_avoiding_singular(sys, min(k, sys.nstates - 3), s, tol, K=K, transpose=transpose))
            f = (s, lam, V)
        out.append(f)
    if not rightmost:
        return out
    far = rightmost_pairs if rightmost_pairs is not None else rightmost_search(sys, K)
    return out, far, rightmost_pairs is not None and search.rightmost_settled


def _widening_search(sys, sigma, k: int, tol: float):
    """The ``k`` eigenpairs nearest ``sigma``, with ``k`` doubled while the farthest one is unstable."""
    k = min(k, sys.nstates - 3)
    while True:
        lam, V, used = _eigs_avoiding_singular(sys, k, sigma, tol)
        if lam.size == 0 or lam[np.argmax(np.abs(lam - used))].real <= 0 or k >= sys.nstates - 3:
            return lam, V, used
        k = min(2 * k, sys.nstates - 3)
        log.info("all %d eigenvalues nearest %s are unstable: searching %d", lam.size, sigma, k)


def _eigs_avoiding_singular(sys, k, sigma, tol, *, K=None, transpose=False):
    """:func:`finite_eigs` at ``sigma`` (eigenvalues, vectors, the shift used), moved a little if singular there."""
    for attempt in range(4):
        try:
            return (*finite_eigs(sys, k=k, sigma=sigma, K=K, vectors=True, tol=tol, transpose=transpose), sigma)
        except SolverError:  # an eigenvalue at the shift (or, with K, one that K moves)
            if attempt == 3:
                raise
            sigma = sigma + 1e-3 * (1 + abs(sigma)) * (1 + 0.5j)
            log.info("the shifted matrix is singular: search shift moved to %s", sigma)


def rightmost_search(sys, K: np.ndarray | None = None, k: int = DETECTOR_COUNT, *, unstable_only: bool = True):
    """Converged eigenpairs of largest real part of ``Πᵀ M⁻¹ (A − BK)`` that lie right of the imaginary axis.

    ARPACK (largest real part) on the forward operator, one mass saddle-point solve per step,
    :data:`DETECTOR_RESTARTS` restarts at most; the eigenpairs it has converged when it stops are
    returned if unstable (ARPACK's residual test makes them eigenpairs, wherever they are).
    This catches unstable eigenvalues that are extreme in the spectrum (far from the origin and
    from every shift) and costs little where it does not converge (stiff flow operators).
    ``unstable_only=False`` returns the stable ones it converged too (not the ``n_p`` zeros of the
    operator on ``range(M⁻¹G)``).
    """
    n = sys.n_v
    k = min(k, sys.nstates - 2)
    if k < 1:
        return np.zeros(0, complex), np.zeros((n, 0), complex)

    def matvec(x):
        x = np.asarray(x).reshape(n)
        y = sys.operator.apply_A(x)
        if K is not None:
            y = y - sys.B @ (K @ x)
        return sys.operator.solve_mass(y)

    op = spla.LinearOperator((n, n), matvec=matvec, dtype=float)
    v0 = sys.operator.solve_mass(sys.operator.apply_M(np.random.default_rng(1).standard_normal(n)))
    ncv = min(sys.nstates - 1, DETECTOR_NCV)
    try:
        with openblas_single_thread():
            lam, V = spla.eigs(op, k=k, which="LR", v0=v0, ncv=ncv, tol=1e-10, maxiter=DETECTOR_RESTARTS)
    except spla.ArpackNoConvergence as exc:
        lam, V = exc.eigenvalues, exc.eigenvectors
    lam, V = np.asarray(lam), np.asarray(V)
    # the operator is 0 on range(M⁻¹G): rounding shows those n_p eigenvalues as ±1e-14
    scale = np.abs(lam).max(initial=0.0)
    keep = lam.real > 1e-10 * scale if unstable_only else np.abs(lam) > 1e-10 * scale
    return lam[keep], V[:, keep]


def axis_band(eigenvalues: np.ndarray) -> float:
    """``AXIS_BAND · ρ`` for the spectral radius ``ρ`` of ``eigenvalues``: real parts above ``−`` this are not stable.

    Example
    -------
    >>> axis_band(np.array([-2.0, 1e-12, 0.5j]))
    2e-08
    """
    return AXIS_BAND * float(np.abs(eigenvalues).max()) if np.size(eigenvalues) else 0.0


def search_band(sys, lam: np.ndarray) -> float:
    """:data:`AXIS_BAND` times the larger of ``max |lam|`` and ``τ = ‖A‖₁/‖M‖₁``: the band of a searched system.

    A search sees a few eigenvalues, not the spectral radius; ``τ`` stands in for it.
    """
    tau = abs(float(np.real(sys.operator.anchor_shift(np.float64))))
    return AXIS_BAND * max(float(np.abs(lam).max()) if np.size(lam) else 0.0, tau)


def _chosen(lam: np.ndarray, strict: bool, clearance: float) -> np.ndarray:
    band = axis_band(lam)
    return lam.real > band if strict else lam.real >= -max(band, clearance)


def _dense_unstable(sys):
    """Eigenpairs of the projected model that are not stable (all of them), lifted to velocities."""
    with openblas_all_threads():
        p = sys.projected()
        lam, vl, vr = sla.eig(p.A, left=True, right=True)
    sel = _chosen(lam, strict=False, clearance=0.0)
    lam, vl, vr = lam[sel], vl[:, sel], vr[:, sel]
    order = np.lexsort((-lam.imag, -lam.real))
    lam, vl, vr = lam[order], vl[:, order], vr[:, order]
    H, W = p.T @ vr, p.T @ vl
    MH = sys.operator.apply_M(H)
    scale = np.sum(W.conj() * MH, axis=0)
    defective = np.abs(scale) < 1e-12 * np.linalg.norm(W, axis=0) * np.linalg.norm(MH, axis=0)
    if np.any(defective):
        raise ConvergenceError(f"the eigenvalues {np.round(lam[defective], 6)} are defective (a Jordan block, as of an "
                               "integrator chain): they have no basis of eigenvectors; bernoulli, stabilize and lqr "
                               "work on their invariant subspace instead")
    return lam.astype(complex), H.astype(complex), (W / np.conj(scale)).astype(complex)


#: ``[Â − zI, B̂]`` (blocks scaled by their norms) with a smallest singular value below this has
#: lost rank: ``B`` cannot reach the mode at ``z`` (the PBH test).
PBH_TOL = 1e-10


def _reachable(p, z: complex) -> bool:
    """PBH test of the projected model ``p`` at ``z``: ``rank [Â − zI, B̂]`` full."""
    n = p.A.shape[0]
    shifted = (p.A - z * np.eye(n)) / max(np.linalg.norm(p.A, 2), abs(z), np.finfo(float).tiny)
    B = p.B / max(np.linalg.norm(p.B, 2), np.finfo(float).tiny)
    return bool(np.linalg.svd(np.hstack([shifted, B]), compute_uv=False)[n - 1] >= PBH_TOL)


@dataclass
class UnstableSubspace:
    """The part of the spectrum a ``K0`` must move, with bases of its right and left invariant subspaces.

    Attributes
    ----------
    eigenvalues : ndarray
        The eigenvalues (conjugate pairs adjacent).
    H, W : ndarray
        Velocity bases (columns in ``ker Gᵀ``) of the right and the left invariant subspace, with
        ``Wᴴ M H = I``: eigenvectors where ``eigenvectors``, real Schur vectors otherwise.
    eigenvectors : bool
        Whether the columns are eigenvectors (``Wᴴ A H`` diagonal).
    on_axis : int
        Eigenvalues within the band around the imaginary axis that ``strict`` left out.
    """

    eigenvalues: np.ndarray
    H: np.ndarray
    W: np.ndarray
    eigenvectors: bool
    on_axis: int = 0


def unstable_subspace(sys, *, strict: bool = False, clearance: float = 0.0, search_shifts=(),
                      k: int = SEARCH_COUNT) -> UnstableSubspace:
    """The eigenvalues not in the open left half-plane, with bases of their invariant subspaces.

    Small systems (analysed densely): every eigenvalue with ``Re λ ≥ −max(``:func:`axis_band`
    ``, clearance)`` (with ``strict``: ``> +axis_band``, the strictly unstable ones), by ordered
    real Schur forms of the projected ``Â`` and ``Âᵀ``, so defective eigenvalues (integrator
    chains) and those on the imaginary axis are included; a stable one in the band that ``B``
    cannot reach is left out (it needs no moving).  Large ones: the eigenpairs of
    :func:`find_unstable`.

    Example
    -------
    >>> from descriptorlqr.hard_systems import double_integrator
    >>> unstable_subspace(double_integrator()).eigenvalues
    array([0.+0.j, 0.+0.j])
    """
    if not analysed_densely(sys):
        lam, H, W = find_unstable(sys, search_shifts=search_shifts, k=k, detector=False)
        return UnstableSubspace(lam, H, W, True)
    with openblas_all_threads():
        p = sys.projected()
        lam = lam_all = sla.eigvals(p.A)
        band = axis_band(lam)
        limit = -max(band, clearance)
        # a stable eigenvalue next to the axis that B cannot reach needs no moving and cannot be moved
        left_alone = [z for z in lam[(lam.real < 0) & _chosen(lam, strict, clearance)] if not _reachable(p, z)]

        def chosen(re, im):
            if any(abs(complex(re, im) - z) <= 1e-8 * max(1.0, abs(z)) for z in left_alone):
                return False
            return re > band if strict else re >= limit

        _, U, dim = sla.schur(p.A, output="real", sort=chosen)
        _, V, dim_left = sla.schur(p.A.T, output="real", sort=chosen)
    lam = np.array([z for z in lam if chosen(z.real, z.imag)], dtype=complex)
    lam = lam[np.lexsort((-lam.imag, -lam.real))]
    if not dim == dim_left == lam.size:
        raise ConvergenceError(f"the invariant subspace of the eigenvalues {np.round(lam, 6)} could not be separated "
                               "from the rest of the spectrum (eigenvalues next to the band around the imaginary axis)")
    H, W = p.T @ U[:, :dim], p.T @ V[:, :dim]
    W = W @ np.linalg.inv(H.T @ sys.operator.apply_M(W))  # Wᵀ M H = I
    on_axis = int(np.count_nonzero(np.abs(lam_all.real) <= band)) if strict else 0
    return UnstableSubspace(lam, H, W, False, on_axis)


@dataclass
class ClosedLoopSpectrum:
    """Closed-loop eigenvalues found by :func:`closed_loop_spectrum`.

    Attributes
    ----------
    eigenvalues : ndarray
        Sorted by decreasing real part, without duplicates: all finite ones for small systems,
        the :data:`CLOSED_LOOP_COUNT` rightmost found for large ones.
    unstable : ndarray
        Those in the closed right half-plane (empty for a stabilising feedback).
    method : str
        ``'dense'`` (complete) or ``'search'``.
    """

    eigenvalues: np.ndarray
    unstable: np.ndarray
    method: str


def closed_loop_spectrum(sys, K: np.ndarray, *, shifts=(), count: int = CLOSED_LOOP_COUNT,
                         transpose: bool = True) -> ClosedLoopSpectrum:
    """Finite eigenvalues of ``A − BK`` on ``ker Gᵀ``, for the certificate of a feedback.

    Small systems: every eigenvalue of the projected ``Â − B̂K̂``.  Large ones: the searches
    near the origin and ``shifts`` (the Riccati solvers give the mirrored ADI shifts nearest the
    axis, whose transposed factorisations they have cached, and the caller's search shifts), and
    the rightmost-eigenvalue search on ``Πᵀ M⁻¹ (A − BK)`` — all in one rational Krylov space, the
    last as its infinite pole; none of them depends on the flow-tuned ``sys.search_shifts``,
    which only say where the open loop's instabilities are.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, unstable=[0.5], seed=0)
    >>> spec = closed_loop_spectrum(sys, sys.lqr(lam=1.0).K)
    >>> spec.unstable.size, spec.method
    (0, 'dense')
    """
    if sys.nstates <= DENSE_EIG_MAX_STATES:
        with openblas_all_threads():
            p = sys.projected()
            lam = sla.eigvals(p.A - p.B @ (K @ p.T))
        lam = lam[np.lexsort((-lam.imag, -lam.real))]
        return ClosedLoopSpectrum(lam, lam[lam.real >= 0], "dense")
    found = []
    poles = _unique_shifts((origin(sys), *np.atleast_1d(np.asarray(shifts, dtype=complex))))
    near, (far, _), _ = _searches(sys, poles, SEARCH_COUNT, 1e-8, K=K, transpose=transpose, rightmost=DETECTOR_COUNT)
    for s, lam, _ in near:
        found.extend([lam, lam.conj()] if complex(s).imag else [lam])
    found.extend([far, far.conj()])
    lam = np.concatenate(found)
    lam, _ = _unique(lam, np.zeros((1, lam.size)), rtol=1e-6)
    spurious = [z for z in lam[lam.real >= 0] if not _confirmed(sys, K, z, transpose)]
    if spurious:
        log.warning("closed-loop check: the Ritz values %s are not confirmed by inverse iteration next to them "
                    "(no eigenvalue there: the pseudospectrum of a stiff, non-normal operator): left out", spurious)
        lam = np.array([z for z in lam if all(z != w and z != np.conj(w) for w in spurious)])
    return ClosedLoopSpectrum(lam[:count], lam[lam.real >= 0], "search")


def real_where_rounding(lam: np.ndarray, rtol: float = 1e-10) -> np.ndarray:
    """``lam`` with the imaginary parts below ``rtol · max(1, |λ|)`` set to exactly 0 (eigenvalues of a real pencil).

    Example
    -------
    >>> real_where_rounding(np.array([-0.547 - 1.02e-14j, 1 + 2j]))
    array([-0.547+0.j,  1.   +2.j])
    """
    lam = np.asarray(lam, dtype=complex)
    return np.where(np.abs(lam.imag) < rtol * np.maximum(1.0, np.abs(lam)), lam.real + 0j, lam)


def rightmost_eigs(sys, k: int | None = None, *, shifts=(), tol: float = 1e-8) -> np.ndarray:
    """The ``k`` rightmost finite eigenvalues, conjugate pairs whole, real ones real, by decreasing real part.

    Systems analysed densely (:func:`analysed_densely`): every eigenvalue of the projected model,
    the ``k`` rightmost of them (all for ``k=None``).  Larger ones: the searches near the origin,
    ``sys.search_shifts`` and ``shifts`` with at least ``k`` eigenvalues each, and the
    converged eigenvalues of :func:`rightmost_search` (stable ones too); the ``k`` rightmost of
    those found (default :data:`CLOSED_LOOP_COUNT`), an unstable Ritz value kept only where inverse
    iteration next to it confirms it.  A stable eigenvalue far from every shift and not converged
    by the rightmost search (a stiff flow operator's) can be missed.  A pair the ``k``-th place
    would cut is returned whole (``k + 1`` values).

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> np.round(rightmost_eigs(random_ode(30, unstable=[0.4, 0.1 + 2j], seed=1), k=2), 6)
    array([0.4+0.j, 0.1+2.j, 0.1-2.j])
    """
    if analysed_densely(sys):
        with openblas_all_threads():
            lam = sla.eigvals(sys.projected().A)
    else:
        k = CLOSED_LOOP_COUNT if k is None else k
        count = min(max(SEARCH_COUNT, k), sys.nstates - 3)
        near = _searches(sys, _search_shifts(sys, shifts), count, tol)
        far, _ = rightmost_search(sys, k=min(max(DETECTOR_COUNT, k), count), unstable_only=False)
        lam = np.concatenate([far, *(z for _, z, _ in near)])
        lam, _ = _unique(np.concatenate([lam, lam.conj()]), np.zeros((1, 2 * lam.size)), rtol=1e-6)
        lam = np.array([z for z in lam if z.real < 0 or _confirmed(sys, None, z, False)], dtype=complex)
    lam = real_where_rounding(lam)
    upper = lam[lam.imag >= 0]  # each pair from its upper member: the two are exact conjugates
    lam = np.concatenate([upper, np.conj(upper[upper.imag > 0])])
    lam = lam[np.lexsort((-lam.imag, -lam.real))]
    if k is None or k >= lam.size:
        return lam
    chosen = lam[:k]
    cut = [z for z in chosen if z.imag != 0 and np.conj(z) not in chosen]
    return lam[np.isin(lam, np.concatenate([chosen, np.conj(cut)]))]


def _confirmed(sys, K, z: complex, transpose: bool) -> bool:
    """Whether inverse iteration next to ``z`` on ``A − BK`` converges to an eigenvalue next to ``z``.

    A Ritz value of the rational space's rightmost part can pass its residual test far out in
    the right half-plane, where a stiff non-normal operator has pseudospectrum but no eigenvalue;
    inverse iteration there goes to the nearest true eigenvalue, whose Rayleigh quotient is then
    far from ``z``.  A true unstable eigenvalue is confirmed in a few steps.
    """
    op = sys.operator
    rng = np.random.default_rng(0)
    x = op.solve_mass(op.apply_M(rng.standard_normal(sys.n_v))).astype(complex)
    y = inverse_iteration(sys, z, x, K, transpose=transpose, steps=4)
    Fy = op.apply_A(y, transpose=transpose)
    if K is not None:
        Fy = Fy - (K.T @ (sys.B.T @ y) if transpose else sys.B @ (K @ y))
    theta = complex(y.conj() @ Fy / (y.conj() @ op.apply_M(y)))
    return theta.real >= 0 and abs(theta - z) <= CONFIRM_RTOL * max(1.0, abs(z))


#: An unstable closed-loop Ritz value counts as an eigenvalue when inverse iteration next to it
#: gives a Rayleigh quotient this close (relative) and unstable too.
CONFIRM_RTOL = 1e-3
#: Relative distance of the inverse-iteration shift from the eigenvalue: each step gains
#: ``log10(gap / distance)`` digits, about 3-4 here.  Much closer, the shifted matrix is so nearly
#: singular that the refinement of its solves stalls now and then (and ``K0`` comes out complex and
#: wrong); at this distance every solve refines (``docs/benchmarks.md``, "K0 and the eigenvalue
#: searches").
INVERSE_ITERATION_OFFSET = 1e-4
#: Refinement tolerance (relative to the right-hand side) of the inverse-iteration solves.  Their
#: solutions are ~1/offset times larger than the right-hand side, and an error along the
#: eigenvector does not matter, while a tighter tolerance is not always reached at this shift.
INVERSE_ITERATION_REFINE_TOL = 1e-8


def inverse_iteration(sys, lam: complex, x: np.ndarray, K, *, transpose: bool, steps: int = 3) -> np.ndarray:
    """``steps`` of inverse iteration next to ``lam`` from ``x`` (unit norm result).

    The shift is ``lam`` moved by :data:`INVERSE_ITERATION_OFFSET` (relative); the ARPACK
    eigenvalue is much closer to the true one than that.  Three steps from the ARPACK vector
    (accurate to ~1e-8) reach working accuracy.
    """
    q = -(lam + INVERSE_ITERATION_OFFSET * (1 + abs(lam)))
    update = feedback_update(K, sys.B, transpose)
    y = x / np.linalg.norm(x)
    for _ in range(steps):
        y = sys.operator.solve(q, sys.operator.apply_M(y), transpose=transpose, update=update,
                               refine_tol=INVERSE_ITERATION_REFINE_TOL)
        y /= np.linalg.norm(y)
    return y


def _rayleigh_quotient(sys, right: np.ndarray, left: np.ndarray, K) -> complex:
    """Two-sided Rayleigh quotient ``ωᴴ (A − BK) h / ωᴴ M h`` (both vectors in ``ker Gᵀ``)."""
    Ah = sys.operator.apply_A(right)
    if K is not None:
        Ah = Ah - sys.B @ (K @ right)
    return complex(left.conj() @ Ah / (left.conj() @ sys.operator.apply_M(right)))


def _left_eigenvector(sys, lam: complex, right: np.ndarray, K, steps: int = 5) -> np.ndarray:
    """Left eigenvector ``ω`` (``ωᴴ A = λ ωᴴ M`` on ``ker Gᵀ``) by inverse iteration on the transposed pencil.

    One factorisation next to the known eigenvalue; five steps from the projected conjugate of
    the right eigenvector (not close to ``ω`` for the non-normal flow operator).  ``ω`` is scaled
    so that ``ωᴴ M right = 1``.
    """
    y = inverse_iteration(sys, lam, sys.operator.solve_mass(sys.operator.apply_M(right.conj())), K, transpose=True,
                          steps=steps)
    omega = y.conj()
    Mright = sys.operator.apply_M(right)
    scale = omega.conj() @ Mright
    if abs(scale) < 1e-12 * np.linalg.norm(omega) * np.linalg.norm(Mright):
        raise ConvergenceError(f"left and right eigenvectors of {lam} are M-orthogonal: defective eigenvalue?")
    return omega / np.conj(scale)


def _unique(lam, H, rtol=1e-8):
    keep = []
    for i, li in enumerate(lam):
        if all(abs(li - lam[j]) > rtol * max(1.0, abs(li)) for j in keep):
            keep.append(i)
    keep = np.array(keep, dtype=int)
    order = np.lexsort((-lam[keep].imag, -lam[keep].real))
    return lam[keep][order], H[:, keep][:, order]
