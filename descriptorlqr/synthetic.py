"""Small synthetic systems with known unstable spectra, for tests, teaching and dense cross-checks.

The flow models are one family of descriptor systems; these are others, chosen so that the
large-scale solvers meet what the flow does not show: plain ODEs (``G`` with no columns) with
``M = I`` or an SPD ``M ≠ I``, unstable eigenvalues far from the origin or next to the imaginary
axis, many unstable modes, several inputs and outputs, index-2 systems that are not a channel
flow (an Oseen problem on the unit square, structured random ones), and systems that no
feedback can stabilise.  Every generator is deterministic for a given ``seed``.

Example
-------
>>> from descriptorlqr.synthetic import random_ode
>>> sys = random_ode(30, unstable=[0.2, 0.1 + 2j], seed=1)
>>> sys.nstates, sys.ninputs, sys.noutputs
(30, 2, 3)
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .errors import ControlArgument
from .system import DescriptorSystem

__all__ = ["gaussian_ode", "random_ode", "random_index2", "oseen_square", "unstabilizable_ode", "far_diagonal_ode",
           "family"]


def gaussian_ode(n: int, shift: float, *, inputs: int = 2, outputs: int = 3, seed: int = 0) -> DescriptorSystem:
    """``M = I``, ``A = randn(n, n)/√n − shift·I``, ``B = randn(n, inputs)``, ``C = randn(outputs, n)``.

    Drawn in that order from ``numpy.random.default_rng(seed)``; for ``shift`` below about 1
    a few eigenvalues of the circular law's disc of radius 1 lie right of the imaginary axis.

    Parameters
    ----------
    n : int
        Order.
    shift : float
        Moves the spectrum left.
    inputs, outputs : int
        Columns of ``B`` and rows of ``C``.
    seed : int
        Seed of the random matrices.

    Returns
    -------
    DescriptorSystem
        The ODE (``G`` with no columns).

    Raises
    ------
    ControlDimension
        If ``inputs`` or ``outputs`` is 0.

    Examples
    --------
    >>> sys = gaussian_ode(40, 0.7, seed=0)
    >>> int((np.linalg.eigvals(sys.A.toarray()).real > 0).sum())
    3
    """
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) / np.sqrt(n) - shift * np.eye(n)
    B = rng.standard_normal((n, inputs))
    C = rng.standard_normal((outputs, n))
    return DescriptorSystem(sp.identity(n, format="csr"), A, np.zeros((n, 0)), B, C)


def _real_block_diagonal(eigenvalues) -> np.ndarray:
    """Real matrix with the given eigenvalues (``a + bi`` with ``b > 0`` stands for the pair)."""
    blocks = []
    for z in eigenvalues:
        z = complex(z)
        blocks.append(np.array([[z.real, z.imag], [-z.imag, z.real]]) if z.imag > 0 else np.array([[z.real]]))
    return sla.block_diag(*blocks)


def _count(eigenvalues) -> int:
    return sum(2 if complex(z).imag > 0 else 1 for z in eigenvalues)


def _spectrum(n: int, unstable, rng, stable_range=(-4.0, -0.3)) -> np.ndarray:
    """``unstable`` (pairs as ``a + bi``, ``b > 0``) completed by random stable eigenvalues to order ``n``."""
    unstable = [complex(z) for z in unstable]
    if any(z.imag < 0 for z in unstable):
        raise ControlArgument("unstable: give each complex pair once, by its member with positive imaginary part")
    rest = n - _count(unstable)
    if rest < 0:
        raise ControlArgument(f"unstable has {_count(unstable)} eigenvalues, more than n = {n}")
    stable = []
    while _count(stable) < rest:
        re = rng.uniform(*stable_range)
        stable.append(complex(re, rng.uniform(0.2, 4.0)) if rest - _count(stable) >= 2 and rng.random() < 0.5
                      else complex(re, 0.0))
    return _real_block_diagonal(unstable + stable)


def _well_conditioned(n: int, rng, spread: float = 3.0) -> np.ndarray:
    """Random ``V`` with singular values in ``[1, spread]`` (a non-normal but tame eigenbasis)."""
    Q1, _ = np.linalg.qr(rng.standard_normal((n, n)))
    Q2, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (Q1 * np.geomspace(1.0, spread, n)) @ Q2


def _spd(n: int, rng) -> sp.csr_matrix:
    """Sparse SPD tridiagonal-plus-diagonal matrix with eigenvalues in about ``[0.5, 3]``."""
    d = rng.uniform(1.5, 2.5, n)
    off = rng.uniform(-0.4, 0.4, n - 1)
    return sp.diags([off, d, off], [-1, 0, 1], format="csr")


def random_ode(n: int, unstable=(), *, inputs: int = 2, outputs: int = 3, mass: str = "identity",
               seed: int = 0) -> DescriptorSystem:
    """ODE ``M x' = A x + B u`` whose pencil has the given unstable eigenvalues and random stable ones.

    Parameters
    ----------
    n : int
        Order.
    unstable : sequence of complex
        Unstable eigenvalues; a complex pair is given once, by its member with ``Im > 0``.
    inputs, outputs : int
        Columns of ``B`` and rows of ``C`` (Gaussian).
    mass : {'identity', 'spd'}
        ``M = I`` or a random sparse SPD ``M``; ``A = M V D V⁻¹`` keeps the spectrum.
    seed : int
        Seed of the random stable eigenvalues, eigenbasis, ``M``, ``B`` and ``C``.

    Returns
    -------
    DescriptorSystem
        The ODE (``G`` with no columns).

    Raises
    ------
    ControlArgument
        If a member of ``unstable`` has a negative imaginary part, ``unstable`` holds more
        than ``n`` eigenvalues, or ``mass`` is unknown.
    ControlDimension
        If ``inputs`` or ``outputs`` is 0.

    Examples
    --------
    >>> sys = random_ode(50, unstable=[30.0, 1e-3 + 2j], mass="spd", seed=3)
    >>> np.round(sys.bernoulli().eigenvalues, 6)
    array([3.e+01+0.j, 1.e-03+2.j, 1.e-03-2.j])
    """
    rng = np.random.default_rng(seed)
    D = _spectrum(n, unstable, rng)
    V = _well_conditioned(n, rng)
    if mass == "identity":
        M = sp.identity(n, format="csr")
    elif mass == "spd":
        M = _spd(n, rng)
    else:
        raise ControlArgument(f"mass must be 'identity' or 'spd', got {mass!r}")
    A = M @ (V @ np.linalg.solve(V.T, D.T).T)
    B = rng.standard_normal((n, inputs))
    C = rng.standard_normal((outputs, n))
    return DescriptorSystem(M, A, np.zeros((n, 0)), B, C)


def unstabilizable_ode(n: int = 20, *, unreachable: float = 0.5, seed: int = 0) -> DescriptorSystem:
    """ODE with an unstable eigenvalue ``unreachable`` that ``B`` cannot reach (not stabilisable).

    ``A = [[A₁₁, a₁₂], [0, unreachable]]`` and the last row of ``B`` is zero, so the left
    eigenvector ``e_n`` of ``unreachable`` is orthogonal to ``B``.

    Parameters
    ----------
    n : int
        Order (at least 3: ``A₁₁`` has an unstable pair ``0.3 ± i``).
    unreachable : float
        The unstable eigenvalue that ``B`` cannot reach.
    seed : int
        Seed of the random parts.

    Returns
    -------
    DescriptorSystem
        The ODE, two inputs and two outputs.

    Raises
    ------
    ControlArgument
        If ``n`` is below 3.

    Examples
    --------
    >>> sys = unstabilizable_ode(20, unreachable=0.5)
    >>> float(sys.A[19, 19]), float(np.abs(sys.B[19]).max())  # the last mode, and B's last row
    (0.5, 0.0)
    """
    rng = np.random.default_rng(seed)
    A = np.zeros((n, n))
    A[: n - 1, : n - 1] = _spectrum(n - 1, [0.3 + 1j], rng)
    A[: n - 1, n - 1] = rng.standard_normal(n - 1)
    A[n - 1, n - 1] = unreachable
    B = rng.standard_normal((n, 2))
    B[n - 1] = 0.0
    C = rng.standard_normal((2, n))
    return DescriptorSystem(sp.identity(n, format="csr"), A, np.zeros((n, 0)), B, C)


def random_index2(n_v: int, n_p: int, unstable=(), *, inputs: int = 2, outputs: int = 3,
                  seed: int = 0) -> DescriptorSystem:
    """Index-2 system with a prescribed spectrum of the projected pencil.

    ``M`` is sparse SPD, ``G`` a sparse random ``n_v × n_p`` matrix of full column rank, and
    ``A = M T Â Tᵀ M + G R₁ᵀ + R₂ Gᵀ`` with ``T`` an M-orthonormal basis of ``ker Gᵀ``, ``Â``
    real with the eigenvalues ``unstable`` and random stable ones, and random ``R₁, R₂``
    (invisible on ``ker Gᵀ``: they only make ``A`` a general matrix).

    Parameters
    ----------
    n_v, n_p : int
        Velocity and pressure unknowns, ``0 < n_p < n_v``.
    unstable : sequence of complex
        Unstable eigenvalues of the projected pencil; a complex pair is given once, by its
        member with ``Im > 0``.
    inputs, outputs : int
        Columns of ``B`` and rows of ``C`` (Gaussian).
    seed : int
        Seed of all random parts.

    Returns
    -------
    DescriptorSystem
        The index-2 system, ``n_v − n_p`` states.

    Raises
    ------
    ControlArgument
        If not ``0 < n_p < n_v``, a member of ``unstable`` has a negative imaginary part, or
        ``unstable`` holds more than ``n_v − n_p`` eigenvalues.
    ControlDimension
        If ``inputs`` or ``outputs`` is 0.

    Examples
    --------
    >>> sys = random_index2(80, 15, unstable=[0.4, 0.2 + 3j], seed=2)
    >>> sys.nstates
    65
    """
    from .linalg.projection import mass_orthonormal_nullspace

    rng = np.random.default_rng(seed)
    if not 0 < n_p < n_v:
        raise ControlArgument(f"need 0 < n_p < n_v, got n_v = {n_v}, n_p = {n_p}")
    M = _spd(n_v, rng)
    G = sp.random(n_v, n_p, density=min(1.0, 4.0 / n_p), random_state=rng, format="csr")
    G = sp.csr_matrix(G + sp.eye(n_v, n_p, k=-rng.integers(0, n_v - n_p + 1)))  # full column rank
    T = mass_orthonormal_nullspace(M, G)
    n = n_v - n_p
    Ahat = _spectrum(n, unstable, rng)
    V = _well_conditioned(n, rng)
    Ahat = V @ np.linalg.solve(V.T, Ahat.T).T
    MT = M @ T
    A = MT @ Ahat @ MT.T + G @ rng.standard_normal((n_p, n_v)) + rng.standard_normal((n_v, n_p)) @ G.T
    B = rng.standard_normal((n_v, inputs))
    C = rng.standard_normal((outputs, n_v))
    return DescriptorSystem(M, A, G, B, C)


def oseen_square(refine: int = 1, *, viscosity: float = 0.02, wind=(0.15, 0.1), growth: float = 2.5,
                 inputs: int = 2, outputs: int = 3, seed: int = 0) -> DescriptorSystem:
    """Taylor–Hood P2–P1 Oseen operator on the unit square, made unstable by a growth term.

    ``M z' = (−ν S − K(b) + growth·M) z + G p + B u``, ``Gᵀ z = 0``: no-slip on the whole
    boundary, a constant wind ``b``, and ``growth`` moves the spectrum right so that the modes
    with the smallest Stokes eigenvalues become unstable (the defaults: one complex pair,
    ``0.64 ± 0.54i``; ``growth = 3``: four, one of them at ``0.006``).
    One pressure degree of freedom is removed (the pressure is determined up to a constant).
    ``B`` holds smooth random body forces (mass-weighted), ``C`` random velocity samples.

    Parameters
    ----------
    refine : int
        Refinements of the symmetric 8-triangle mesh of the square.
    viscosity : float
        ``ν``.
    wind : tuple of float
        The constant convecting velocity ``b``.
    growth : float
        Multiple of ``M`` added to the operator.
    inputs, outputs : int
        Columns of ``B`` and rows of ``C``.
    seed : int
        Seed of the force amplitudes and of ``C``.

    Returns
    -------
    DescriptorSystem
        The index-2 Oseen system.

    Raises
    ------
    ValueError
        If ``wind`` does not have two components, or ``inputs`` is 0.
    ControlDimension
        If ``outputs`` is 0.

    Examples
    --------
    >>> sys = oseen_square(1)
    >>> sys.n_v, sys.n_p
    (98, 24)
    """
    from skfem import MeshTri

    from .flows.taylor_hood import TaylorHood

    rng = np.random.default_rng(seed)
    fe = TaylorHood.assemble(MeshTri.init_sqsymmetric().refined(refine))
    vb = fe.velocity
    boundary = vb.get_dofs().all()
    free = np.setdiff1d(np.arange(vb.N), boundary)
    w = np.zeros(vb.N)
    for c, value in zip(fe.components, wind, strict=True):
        w[c] = value
    K, _ = fe.convection_matrices(w)
    A = (-(viscosity * fe.S + K) + growth * fe.M)[free][:, free]
    M = fe.M[free][:, free]
    G = fe.D[free][:, 1:]
    x = vb.doflocs[:, free]
    modes = np.stack([np.sin((k + 1) * np.pi * x[0]) * np.sin((k % 2 + 1) * np.pi * x[1]) for k in range(inputs)], 1)
    B = M @ (modes * rng.uniform(0.5, 1.5, inputs))
    C = rng.standard_normal((outputs, free.size)) / np.sqrt(free.size)
    return DescriptorSystem(M, A, G, B, C)


def far_diagonal_ode(n: int = 40, *, unstable: float = 30.0, seed: int = 0) -> DescriptorSystem:
    """Diagonal ODE with one unstable eigenvalue ``unstable`` far from the origin and from any search shift.

    Parameters
    ----------
    n : int
        Order; the stable eigenvalues are ``n − 1`` points of ``[−4, −0.3]``.
    unstable : float
        The unstable eigenvalue.
    seed : int
        Seed of ``B`` (two inputs) and ``C`` (three outputs).

    Returns
    -------
    DescriptorSystem
        The ODE with ``M = I``.

    Examples
    --------
    >>> far_diagonal_ode().nstates
    40
    """
    rng = np.random.default_rng(seed)
    A = sp.diags(np.r_[unstable, -np.linspace(0.3, 4.0, n - 1)])
    return DescriptorSystem(sp.identity(n), A, np.zeros((n, 0)), rng.standard_normal((n, 2)),
                            rng.standard_normal((3, n)))


def family() -> dict:
    """The synthetic test family: name → ``(system, λ)``, every member stabilisable.

    Random ODEs with ``M = I`` and with an SPD ``M``, 0 to 10 unstable eigenvalues (complex pairs,
    one at ``+30``, one at ``0.01 + 1i`` next to the imaginary axis), three random ODEs on which
    unguarded Penzl shifts land on ``−λ_u`` of an unstable eigenvalue ``λ_u``, where the shifted
    matrix of the feedback solves is singular (``ode-issue-seed*``; ``ode-issue-seed7`` cannot be
    certified to 1e-10 in double precision), a single-input single-output one, an Oseen problem on
    the unit square (four unstable modes, one at 0.006) and structured random index-2 systems with
    two and nine unstable modes.  ``tests/test_trust_family.py`` runs each through every method
    against a dense CARE; ``benchmarks/trust_family.py`` tabulates it.

    Returns
    -------
    dict
        ``{name: (DescriptorSystem, lam)}``, eleven members.

    Examples
    --------
    >>> sorted(family())[:2]
    ['index2-nine-unstable', 'index2-random']
    """
    return {
        "ode-stable": (random_ode(30, unstable=[], seed=1), 1.0),
        "ode-issue-seed0": (gaussian_ode(40, 0.7, seed=0), 2.0),
        "ode-issue-seed2": (gaussian_ode(40, 0.7, seed=2), 2.0),
        "ode-issue-seed7": (gaussian_ode(60, 0.6, seed=7), 1.0),
        "ode-spd-mass": (random_ode(40, unstable=[0.3, 0.2 + 1.5j], mass="spd", inputs=3, outputs=2, seed=5), 1.0),
        "ode-ten-unstable": (random_ode(50, unstable=[30.0, 0.01 + 1j, 0.5, 0.2 + 2j, 0.8 + 0.5j, 0.3 + 4j],
                                        inputs=4, outputs=4, seed=6), 1.0),
        "ode-far-diagonal": (far_diagonal_ode(), 1.0),
        "ode-siso": (random_ode(25, unstable=[0.2 + 1j], inputs=1, outputs=1, seed=8), 0.5),
        "oseen-square": (oseen_square(1, growth=3.0), 1.0),
        "index2-random": (random_index2(80, 15, unstable=[0.4, 0.2 + 3j], seed=2), 1.0),
        "index2-nine-unstable": (random_index2(120, 25, unstable=[0.4, 0.2 + 3j, 1e-2 + 1j, 5.0, 1.0 + 0.5j, 0.1],
                                               inputs=3, seed=3), 1.0),
    }
