"""One rational Krylov space for the finite eigenvalues nearest several shifts at once.

The searches for ``K0`` and the closed-loop check want the ``k`` eigenvalues nearest each of a
few shifts (the origin, a flow's shedding shifts, the ADI shifts next to the axis).  ARPACK
builds one shift-and-invert Krylov space per shift, and each needs at least its ``ncv`` solves;
here one real space is built with the shifts as cyclic poles (Ruhe's rational Krylov method),
so what one shift's solves see serves the others too.  With ``F = A − BK`` (or its transpose),
each step solves ``(F − σ M) w = M v`` for the last basis vector ``v`` (a complex pole gives
the real and imaginary parts of ``w``: two vectors from one solve), M-orthonormalises, and
keeps the rational Arnoldi decomposition

    F V H̲ = M V K̲,        V M-orthonormal, in ker Gᵀ.

The eigenpairs nearest a shift ``s`` are its harmonic Ritz pairs (``x = V H̲ y`` with
``(F − θM) x`` orthogonal to ``(F − sM) V H̲``): the plain Ritz values of ``(K, H)`` put spurious
values between the clusters of a dense spectrum, and a shift whose nearest "eigenvalue" is
spurious never settles.  The residual ``F x − θ M x = M V (K̲ − θ H̲) y`` has the norm
``‖(K̲ − θH̲) y‖`` in the coordinates of ``ker Gᵀ``: no solve is needed to test it.  Like the
residual estimates of ARPACK it assumes exact solves; they are refined to a hundredth of ``tol``.

A shift is settled when its ``k`` nearest harmonic Ritz pairs have converged (the rule of an
ARPACK search: its ``k`` wanted Ritz pairs), and takes no more steps; with ``widen``, ``k``
doubles while the farthest of them is unstable.  An infinite pole (a mass solve per step) adds
the rightmost-eigenvalue search to the same space; it reads the plain Ritz values.  What does not
settle within the size limit is reported, and the caller searches there with ARPACK.  Where
the poles' factorisations do not fit the cache together (:data:`CACHE_SHARE`), they are taken
in groups that do (:func:`pole_groups`), one group after the other in the same space, so that
a later group's shifts settle in what the earlier poles built.

The decomposition's residuals are only as good as the solves, which with a large feedback they
are not (see :func:`_verify`), so the pairs returned have their residuals recomputed from the
operators, and a pair that fails sends its shift to ARPACK.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from .errors import ControlArgument, SolverError
from .operators import feedback_update

__all__ = ["rational_search", "RationalSearch", "pole_groups"]

log = logging.getLogger(__name__)

#: Basis vectors at most (and at most what :data:`MEMORY_BYTES` holds): past this, unsettled
#: shifts are left to ARPACK.
MAX_DIMENSION = 400
#: Memory for the basis (a real ``dimension × n`` array).
MEMORY_BYTES = 1 << 30
#: The settled test (one small dense eigenproblem per unsettled shift, ``O(dimension³)``) runs
#: when the space has grown by this factor: where a solve is cheap, testing more often costs more
#: than the solves it saves (``docs/benchmarks.md``, "K0 and the eigenvalue searches").
CHECK_GROWTH = 1.2
#: A returned pair's recomputed residual may exceed the decomposition's test by this factor (the
#: solves are refined to a hundredth of ``tol``).
VERIFY_FACTOR = 10.0
#: The infinite pole stands for the rightmost-eigenvalue search: it takes at most this many steps
#: (the Krylov dimension of ARPACK's search in ``spectrum.rightmost_search``, without its restarts).
RIGHTMOST_STEPS = 60
#: The infinite pole.
INFINITE = complex(np.inf, 0.0)
#: The poles' factorisations and the mass matrix's must fit this share of the operator's cache
#: budget together (as a RADI shift cycle must, ``equations.run.CACHE_FILL``): a cycle through
#: more evicts, on every step, the factorisation needed next.
CACHE_SHARE = 0.9
#: A solve whose orthogonalised remainder is below this fraction of its norm adds no vector and
#: ends the space: the basis spans an invariant subspace (its Ritz values are eigenvalues).
BREAKDOWN = 1e-12


@dataclass
class RationalSearch:
    """Eigenpairs nearest each shift from one rational Krylov space.

    Attributes
    ----------
    found : list
        Per shift (in the order given): ``(sigma, lam, V)`` — the shift used (moved off an
        eigenvalue if the shifted matrix was singular), its ``k`` nearest eigenvalues sorted by
        decreasing real part and unit-norm velocity eigenvectors (columns) — or ``None`` where
        the shift did not settle.
    dimension : int
        Basis vectors built.
    solves : int
        Shifted solves (one per real pole step, one per pair of vectors of a complex pole; the
        mass solves of the infinite pole are not counted).
    rightmost : tuple or None
        With ``rightmost``: ``(lam, V)``, the converged Ritz pairs right of the imaginary axis
        (``None`` if one of them failed the recomputed residual).
    rightmost_settled : bool
        With ``rightmost``: whether the ``rightmost`` Ritz values of largest real part all converged.
    """

    found: list = field(default_factory=list)
    dimension: int = 0
    solves: int = 0
    rightmost: tuple | None = None
    rightmost_settled: bool = False

    @property
    def unsettled(self) -> list:
        """Indices of the shifts that did not settle."""
        return [i for i, f in enumerate(self.found) if f is None]


def rational_search(sys, shifts, k: int, *, K: np.ndarray | None = None, transpose: bool = False,
                    tol: float = 1e-8, widen: bool = False, rightmost: int = 0, verify: str = "all",
                    seed: int = 0, groups: list[list[int]] | None = None,
                    rightmost_until_unstable: bool = False, rightmost_steps: int = RIGHTMOST_STEPS,
                    recheck: bool = True) -> RationalSearch:
    """The ``k`` finite eigenvalues nearest each of ``shifts`` from one rational Krylov space.

    Parameters
    ----------
    sys : DescriptorSystem
        The system; the pencil is ``(A − BK, M)`` on ``ker Gᵀ`` (transposed with ``transpose``).
    shifts : sequence of complex
        The poles; a complex one also stands for its conjugate (the space is real), and its
        eigenvalues are those nearest ``σ`` itself.
    k : int
        Eigenvalues wanted nearest each shift.
    K : ndarray, optional
        Feedback ``(n_r, n_v)``.
    transpose : bool
        Work with ``Aᵀ − KᵀBᵀ`` (whose shifted factorisations the Riccati iterations cache).
    tol : float
        A pair ``(θ, x)`` has converged when its residual, in the coordinates of ``ker Gᵀ`` and
        with ``‖x‖_M = 1``, is at most ``tol · max(1, |θ|)``.
    widen : bool
        Double ``k`` for a shift while the farthest of its ``k`` nearest eigenvalues is unstable.
    rightmost : int
        With ``rightmost > 0`` an infinite pole joins the cycle (a step solves with ``M``:
        ``w = Πᵀ M⁻¹ F v``, the polynomial Krylov space of a rightmost-eigenvalue search) until
        the ``rightmost`` Ritz values of largest real part have converged or it has taken
        :data:`RIGHTMOST_STEPS` steps; the converged unstable Ritz pairs are returned in
        :attr:`RationalSearch.rightmost`.
    verify : {'all', 'unstable'}
        Which returned pairs have their residual recomputed from the operators (see
        :func:`_verify`): all of them (a certificate), or the unstable ones and each shift's
        farthest (where a later check stands behind the result, the farthest deciding a widening).
    seed : int
        Seed of the starting vector.
    groups : list of list of int, optional
        Indices of ``shifts`` whose factorisations fit the cache together (:func:`pole_groups`):
        the space cycles through the first group's poles until they have settled, then goes on
        with the next group's, and so on — one space, so that what the earlier poles built
        serves the later shifts.  A group that does not fit is not a pole (its shifts settle
        only if the space finds their eigenvalues anyway).  Default: all shifts in one group.
    rightmost_until_unstable : bool
        The infinite pole takes no more steps once a settled shift has an unstable eigenvalue
        (the search for ``K0``: what it leaves is checked on the closed loop, and the rightmost
        search is needed only where the shifts find nothing).
    rightmost_steps : int
        Steps of the infinite pole at most (checked with the shifts, so a few more may be taken).
    recheck : bool
        The pairs of a pole that settled before the space stopped growing are computed again
        from the final space (a nearer eigenvalue that has appeared since unsettles it again).
        ``False`` returns them as they settled, for a search that a closed-loop search follows
        anyway (the first search for ``K0``: on level 1 the re-checks were 0.26 s of its 0.57 s
        of dense eigenproblems).

    Returns
    -------
    RationalSearch
        The eigenpairs nearest each settled shift.

    Raises
    ------
    ControlArgument
        If ``verify`` is not one of its two values.
    SolverError
        If a shift stays singular after it has been moved three times.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> search = rational_search(random_ode(60, unstable=[0.4], seed=1), [0.0, 1 + 2j], k=4)
    >>> sigma, lam, V = search.found[0]
    >>> float(np.round(lam[0].real, 6))
    0.4
    """
    if verify not in ("all", "unstable"):
        raise ControlArgument(f"verify must be 'all' or 'unstable', got {verify!r}")
    shifts = [complex(s) for s in shifts]
    groups = [list(range(len(shifts)))] if groups is None else [list(g) for g in groups]
    groups = [g for g in groups if _poles_fit(sys, [shifts[i] for i in g])]
    if not groups:
        log.info("the factorisations of the poles %s do not fit the cache together: no rational search", shifts)
        return RationalSearch(found=[None] * len(shifts))
    limit = max(2, min(MAX_DIMENSION, sys.nstates, MEMORY_BYTES // (8 * sys.n_v)))
    wanted = [min(k, sys.nstates - 3) for _ in shifts]
    update = feedback_update(K, sys.B, transpose)
    refine_tol = max(sys.operator.refine_tol, 1e-2 * tol)
    space = _Space(sys, limit, seed)
    poles = shifts + ([INFINITE] if rightmost else [])  # the shifts, moved where singular, and ∞
    infinite = [len(shifts)] if rightmost else []

    unstable_seen = []
    settled = {}  # pole index -> its pairs when it settled (``recheck=False`` returns these)

    def unsettled(j):
        if j == len(shifts):  # the infinite pole: its rightmost Ritz values converged, or its steps spent
            done = (rightmost_until_unstable and bool(unstable_seen) or space.infinite_steps >= rightmost_steps
                    or _rightmost(space, tol, rightmost)[2])
            if done and not recheck:
                settled[j] = _rightmost(space, tol, rightmost)
            return not done
        near = _settled(space, poles[j], wanted, j, tol, widen, sys.nstates)
        if near is not None and np.any(near[0].real > 0):
            unstable_seen.append(j)
        if near is not None:
            settled[j] = near
        return near is None

    # the origin's factorisation outlives its group where it fits: the shift setup's Arnoldi and
    # the closed-loop check solve there next
    origin = [0.0] if any(s == 0 for s in shifts) else []
    g = 0
    sys.operator.prefer([_solve_shift(poles[i]) for i in groups[0]], transpose=transpose)
    active = groups[0] + infinite  # a settled pole takes no more steps
    next_check = min(limit, 2 * len(active) * min(wanted, default=1))
    step = 0
    while active and not space.full:
        i = active[step % len(active)]
        poles[i] = space.extend(poles[i], update, transpose, refine_tol)
        step += 1
        if space.p < next_check and not space.full:
            continue
        next_check = max(space.p + len(active) + 1, int(CHECK_GROWTH * space.p))
        active = [j for j in active if unsettled(j)]
        while g + 1 < len(groups) and not set(active) & set(groups[g]):  # the group settled: the next one's poles
            g += 1
            sys.operator.prefer(origin + [_solve_shift(poles[i]) for i in groups[g]], transpose=transpose)
            active = [j for j in groups[g] if unsettled(j)] + [j for j in active if j in infinite]
            next_check = min(limit, space.p + 2 * len(groups[g]) * min(wanted, default=1))
    out = RationalSearch(dimension=space.p, solves=space.solves)
    shifts = poles[: len(shifts)]  # as moved off singular ones
    for j, s in enumerate(shifts):  # all of them again: the space has grown since some were settled
        near = settled.get(j) if not recheck else None
        near = _settled(space, s, wanted, j, tol, widen, sys.nstates) if near is None else near
        sigma = s.real if s.imag == 0 else s
        if near is None:
            out.found.append(None)
            continue
        lam, V = near[0], space.vectors(near[1])
        if s.imag == 0:
            lam = np.where(np.abs(lam.imag) < 1e-10 * np.maximum(1, np.abs(lam)), lam.real, lam)
        order = np.lexsort((-lam.imag, -lam.real))
        out.found.append((sigma, lam[order], V[:, order]))
    if rightmost:
        found = settled.get(len(shifts)) if not recheck else None
        theta, Y, out.rightmost_settled = _rightmost(space, tol, rightmost) if found is None else found
        out.rightmost = (theta, space.vectors(Y))
    _verify(sys, out, K, transpose, tol, only_unstable=verify == "unstable")
    log.info("rational Krylov search at %s: dimension %d, %d solves, %d shift(s) unsettled",
             shifts, out.dimension, out.solves, len(out.unsettled))
    return out


def _solve_shift(s: complex) -> complex:
    """The ``q`` of the solves with ``F − sM``: the operator solves ``A(ᵀ) + qM`` (real for a real pole)."""
    return -s if s.imag else -s.real


def _room(cost) -> float:
    """Bytes :data:`CACHE_SHARE` of the cache leaves to the poles beside the mass matrix and the analyses."""
    return CACHE_SHARE * cost.budget_bytes - 2 * cost.shared_bytes - cost.factor_bytes


def _need(cost, s: complex) -> float:
    """Bytes of the factorisation at the pole ``s``."""
    return (cost.complex_ratio if s.imag else 1.0) * cost.factor_bytes


def _poles_fit(sys, shifts) -> bool:
    """Whether the factorisations at ``shifts`` and the mass matrix's fit :data:`CACHE_SHARE` of the cache."""
    cost = sys.operator.factor_cost()
    return sum(_need(cost, s) for s in shifts) <= _room(cost)


def pole_groups(sys, shifts) -> list[list[int]]:
    """Indices of ``shifts``, in order, packed into groups whose factorisations fit the cache together.

    A group is the poles a :func:`rational_search` cycles through together (:data:`CACHE_SHARE`
    of the cache holds their factorisations and the mass matrix's) before it goes on with the
    next group's in the same space; consecutive shifts share a group while they fit, so
    neighbouring discs are searched together.  A shift that does not fit even alone is a group of
    its own, which :func:`rational_search` takes no steps with.

    Parameters
    ----------
    sys : DescriptorSystem
        Its operator's :meth:`factor_cost` gives the sizes and the budget.
    shifts : sequence of complex
        The poles (a complex one costs ``complex_ratio`` real factorisations).

    Returns
    -------
    list of list of int
        Every index once, in order.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> pole_groups(random_ode(30, seed=0), [0.0, 0.5, 1 + 2j])
    [[0, 1, 2]]
    """
    cost = sys.operator.factor_cost()
    room = _room(cost)
    groups, used = [], 0.0
    for i, s in enumerate(complex(s) for s in shifts):
        need = _need(cost, s)
        if groups and used + need <= room:
            groups[-1].append(i)
            used += need
        else:
            groups.append([i])
            used = need
    return groups


def _settled(space, s: complex, wanted: list, j: int, tol: float, widen: bool, nstates: int):
    """``(θ, y)`` of the ``wanted[j]`` pairs nearest ``s`` if they have converged, else ``None``.

    With ``widen``, ``wanted[j]`` doubles while the farthest of them is unstable.
    """
    theta, Y, converged = space.harmonic_ritz(s, tol)
    while True:
        near = np.argsort(np.abs(theta - s), kind="stable")[: wanted[j]]
        if near.size < wanted[j] or not converged[near].all():
            return None
        if not widen or theta[near[-1]].real <= 0 or wanted[j] >= nstates - 3:
            return theta[near], Y[:, near]
        wanted[j] = min(2 * wanted[j], nstates - 3)
        log.info("all %d eigenvalues nearest %s are unstable: searching %d", near.size, s, wanted[j])


def _verify(sys, out: RationalSearch, K, transpose: bool, tol: float, *, only_unstable: bool = False) -> None:
    """Recompute the residual of every returned pair from ``A``, ``B``, ``K`` and ``M``; drop what fails.

    The decomposition's residuals assume exact solves.  A solve with a large feedback is exact
    only to its backward error, and then Ritz values that are no eigenvalues can pass the
    decomposition's test.  So each pair is checked once more (:func:`_residuals_pass`; with
    ``only_unstable`` the unstable ones and each shift's farthest); a shift with a failing pair
    counts as unsettled, and failing rightmost pairs leave ``out.rightmost`` ``None``.
    """
    groups = [f[1:] for f in out.found if f is not None] + ([out.rightmost] if out.rightmost else [])
    if not groups:
        return
    lam = np.concatenate([g[0] for g in groups])
    X = np.hstack([g[1] for g in groups])
    checked = np.ones(lam.size, bool)
    if only_unstable:
        checked = lam.real > 0
        at = 0
        for f in out.found:
            if f is not None and f[1].size:
                checked[at + np.argmax(np.abs(f[1] - f[0]))] = True
                at += f[1].size
    ok = np.ones(lam.size, bool)
    ok[checked] = _residuals_pass(sys, lam[checked], X[:, checked], K, transpose, tol)
    at = 0
    for j, f in enumerate(out.found):
        if f is None:
            continue
        passed = ok[at: at + f[1].size].all()
        at += f[1].size
        if not passed:
            log.warning("rational Krylov search: a pair near %s fails the recomputed residual; searching again there",
                        f[0])
            out.found[j] = None
    if out.rightmost is not None and not ok[at:].all():
        log.warning("rational Krylov search: a rightmost pair fails the recomputed residual")
        out.rightmost = None


def _residuals_pass(sys, lam, X, K, transpose: bool, tol: float) -> np.ndarray:
    """``‖Tᵀ (F x − θ M x)‖ ≤ VERIFY_FACTOR · tol · max(1, |θ|) ‖x‖_M`` for each pair (one block mass solve)."""
    if not lam.size:
        return np.ones(0, bool)
    op = sys.operator
    FX = op.apply_A(X.real, transpose=transpose) + 1j * op.apply_A(X.imag, transpose=transpose)
    if K is not None:
        U, W = (K.T, sys.B) if transpose else (sys.B, K.T)
        FX -= U @ (W.T @ X)
    R = FX - (op.apply_M(X.real) + 1j * op.apply_M(X.imag)) * lam
    P = sys.operator.solve_mass(np.hstack([R.real, R.imag]))
    P = P[:, : lam.size] + 1j * P[:, lam.size:]
    norm = np.sqrt(np.abs(np.sum(P.conj() * op.apply_M(P), axis=0)))
    scale = np.sqrt(np.abs(np.sum(X.conj() * op.apply_M(X), axis=0)))
    return norm <= VERIFY_FACTOR * tol * np.maximum(1.0, np.abs(lam)) * scale


def _rightmost(space, tol: float, count: int):
    """Converged Ritz pairs right of the axis ``(θ, y)``; whether the ``count`` rightmost Ritz values converged."""
    theta, Y, converged = space.ritz(tol)
    order = np.argsort(-theta.real, kind="stable")[:count]
    done = order.size == count and bool(converged[order].all())
    keep = converged & (theta.real > 0)
    return theta[keep], Y[:, keep], done


class _Space:
    """The real basis ``V`` (rows, M-orthonormal) and the decomposition ``F V H̲ = M V K̲``.

    ``p`` basis vectors and ``q`` columns of ``H̲`` and ``K̲``: ``p = q + 1`` while the space
    grows; ``p = q`` after a breakdown (``V`` spans an invariant subspace, the residuals vanish).
    """

    def __init__(self, sys, limit: int, seed: int):
        self.sys, self.limit = sys, limit
        self.V = np.zeros((limit + 1, sys.n_v))
        self.H = np.zeros((limit + 2, limit + 2))
        self.K = np.zeros((limit + 2, limit + 2))
        v = sys.operator.solve_mass(sys.operator.apply_M(np.random.default_rng(seed).standard_normal(sys.n_v)))
        self.V[0] = v / np.sqrt(v @ sys.operator.apply_M(v))
        self.p, self.q = 1, 0
        self.solves = 0
        self.infinite_steps = 0
        self.full = False
        self._pairs = {}  # target -> ((p, q), pairs): the last check's, reused while the space has not grown

    def extend(self, s: complex, update, transpose: bool, refine_tol: float) -> complex:
        """One step with the pole ``s`` (moved off an eigenvalue if singular there); returns the pole used."""
        if np.isinf(s.real):
            self._extend_infinite(update, transpose)
            return s
        pair = s.imag != 0
        # a space of the full state dimension takes one more step: it breaks down, and is invariant
        if self.p + (2 if pair else 1) > self.limit and self.limit < self.sys.nstates:
            self.full = True
            return s
        rhs = self.sys.operator.apply_M(self.V[self.p - 1])
        for attempt in range(4):
            try:
                w = self.sys.operator.solve(_solve_shift(s), rhs, transpose=transpose, update=update,
                                            refine_tol=refine_tol)
                break
            except SolverError:  # an eigenvalue at the pole (or, with K, one that K moves)
                if attempt == 3:
                    raise
                s = s + 1e-3 * (1 + abs(s)) * (1 + 0.5j)
                pair = True
                log.info("the shifted matrix is singular: pole moved to %s", s)
        self.solves += 1
        last, first = self.p - 1, self.q  # the vector solved with, the first new column
        for part in ((w.real, w.imag) if pair else (w,)):
            self._append(np.array(part, dtype=float))
        H, K, rows = self.H, self.K, self.p
        if pair:  # F [u1, u2] = M [u1, u2] [[a, b], [−b, a]] + M [v, 0]
            a, b = s.real, s.imag
            h1, h2 = H[:rows, first].copy(), H[:rows, first + 1].copy()
            K[:rows, first], K[:rows, first + 1] = a * h1 - b * h2, b * h1 + a * h2
        else:
            K[:rows, first] = s.real * H[:rows, first]
        K[last, first] += 1.0
        self.q = min(self.q, self.p)  # two breakdowns in a pair: its second relation is redundant
        return s

    def _extend_infinite(self, update, transpose: bool) -> None:
        """A step with the infinite pole: ``M w = F v`` on ``ker Gᵀ``, so ``F V e_last = M V h``."""
        if self.p + 1 > self.limit and self.limit < self.sys.nstates:
            self.full = True
            return
        v = self.V[self.p - 1]
        Fv = self.sys.operator.apply_A(v, transpose=transpose)
        if update is not None:
            U, W = update
            Fv = Fv - U @ (W.T @ v)
        w = self.sys.operator.solve_mass(Fv)
        last, first = self.p - 1, self.q
        self._append(np.array(w, dtype=float))
        rows = self.p
        self.K[:rows, first] = self.H[:rows, first]
        self.H[:rows, first] = 0.0
        self.H[last, first] = 1.0
        self.infinite_steps += 1

    def ritz(self, tol: float):
        """Ritz values of the pencil ``(K, H)``, their coefficient vectors and which have converged.

        The residual of ``x = V H̲ y`` is the last row of ``(K̲ − θ H̲) y`` (the others vanish);
        after a breakdown it is zero.
        """
        p, q = self.p, self.q
        if self._pairs.get(INFINITE, (None,))[0] == (p, q):
            return self._pairs[INFINITE][1]
        theta, Y = sla.eig(self.K[:q, :q], self.H[:q, :q])
        finite = np.isfinite(theta)
        theta, Y = theta[finite], Y[:, finite]
        X = self.H[:p, :q] @ Y
        scale = np.linalg.norm(X, axis=0)
        if p == q:
            residual = np.zeros(theta.size)
        else:
            residual = np.abs((self.K[q, :q] @ Y) - theta * (self.H[q, :q] @ Y))
        with np.errstate(divide="ignore", invalid="ignore"):
            converged = residual <= tol * np.maximum(1.0, np.abs(theta)) * scale
        self._pairs[INFINITE] = ((p, q), (theta, Y, converged & (scale > 0)))
        return self._pairs[INFINITE][1]

    def _append(self, u: np.ndarray) -> None:
        """A column of ``H̲``: ``u`` M-orthogonalised against the basis (twice), its remainder the next vector."""
        p, V, apply_M = self.p, self.V[: self.p], self.sys.operator.apply_M
        h = np.zeros(p)
        Mu = apply_M(u)
        start = np.sqrt(max(u @ Mu, 0.0))
        for _ in range(2):
            c = V @ Mu
            u -= c @ V
            h += c
            Mu = apply_M(u)
        self.H[:p, self.q] = h
        self.q += 1
        beta = np.sqrt(max(u @ Mu, 0.0))
        if beta <= BREAKDOWN * start or p >= self.sys.nstates:  # u lies in the span: the space is invariant
            self.full = True
            return
        self.V[p] = u / beta
        self.H[p, self.q - 1] = beta
        self.p = p + 1

    def harmonic_ritz(self, s: complex, tol: float):
        """Harmonic Ritz values for the target ``s``, their coefficient vectors and which have converged.

        ``Lᵀ L y = (θ − s) Lᵀ H̲ y`` with ``L = K̲ − s H̲`` (the orthogonality condition in the
        coordinates of ``ker Gᵀ``), solved as ``R⁻¹ Qᵀ H̲ y = y / (θ − s)`` with ``L = Q R``: no
        squared condition number, and a standard eigenproblem whose largest eigenvalues are the
        ones wanted.
        """
        p, q = self.p, self.q
        if self._pairs.get(s, (None,))[0] == (p, q):
            return self._pairs[s][1]
        H, K = self.H[:p, :q], self.K[:p, :q]
        L = K - s * H if s.imag else K - s.real * H
        Q, R = np.linalg.qr(L)
        with np.errstate(divide="ignore", invalid="ignore"):
            T = sla.solve_triangular(R, Q.conj().T @ H, check_finite=False)
        if not np.all(np.isfinite(T)):  # s is an eigenvalue of the projected pencil: nothing to test
            return np.zeros(0, complex), np.zeros((q, 0), complex), np.zeros(0, bool)
        mu, Y = sla.eig(T)
        keep = np.abs(mu) > np.finfo(float).eps * np.abs(mu).max(initial=0.0)
        mu, Y = mu[keep], Y[:, keep]
        theta = s + 1.0 / mu
        X = H @ Y
        residual = np.linalg.norm(K @ Y - theta * X, axis=0) / np.linalg.norm(X, axis=0)
        self._pairs[s] = ((p, q), (theta, Y, residual <= tol * np.maximum(1.0, np.abs(theta))))
        return self._pairs[s][1]

    def vectors(self, Y: np.ndarray) -> np.ndarray:
        """Unit-norm eigenvector columns ``V H̲ y`` (real products: ``V`` is never copied to complex).

        ``Y`` may have fewer rows than the space has columns: coefficients from when it was smaller.
        """
        C = self.H[: self.p, : Y.shape[0]] @ Y
        Vt = self.V[: self.p].T
        X = Vt @ C.real + 1j * (Vt @ C.imag)
        return X / np.linalg.norm(X, axis=0)
