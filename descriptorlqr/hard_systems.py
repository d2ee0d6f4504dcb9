"""Small systems a control engineer brings that the flow models never show.

The flows have a non-singular ``A``, many states and unstable modes well inside the right
half-plane.  The systems here are the first ones of every control course and the corners of the
theory: integrators (singular ``A``), nilpotent chains, eigenvalues at or next to the origin and on
the imaginary axis, a periodic Laplacian, a Hamiltonian with eigenvalues next to the imaginary axis,
pairs at the edge of stabilisability, badly scaled input weights, one- and two-state systems, a
non-diagonal mass matrix, small random systems like those of python-control's tests, and an
index-2 system written to Matrix Market files and read back without its search hints.  Each
member is stabilisable and detectable, so its stabilising Riccati solution exists; the tests run
every method on each against a dense reference (``tests/test_hard_systems.py``), and
``benchmarks/hard_systems.py`` tabulates them.

Example
-------
>>> from descriptorlqr.hard_systems import double_integrator
>>> double_integrator().nstates
2
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .system import DescriptorSystem

__all__ = ["HardCase", "double_integrator", "ode", "hard_family"]


@dataclass
class HardCase:
    """A member of :func:`hard_family`: the system and the weights of its LQR problem.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    Qy, R : ndarray
        Output weight (``p × p``) and input weight (``m × m``) of ``∫ yᵀ Qy y + uᵀ R u dt``
        (``lqr(case.sys, Qy=case.Qy, R=case.R)``).
    note : str
        What makes it hard.
    stable : bool
        Whether ``A`` is stable (then ``lyap`` applies to it).
    scale : float
        Size of the input matrix where it is badly scaled (see :meth:`reference`), else 1.

    Examples
    --------
    >>> case = HardCase(double_integrator(), np.eye(1), np.eye(1), "x'' = u")
    >>> case.reference().shape
    (1, 2)
    """

    sys: DescriptorSystem
    Qy: np.ndarray
    R: np.ndarray
    note: str
    stable: bool = False
    scale: float = 1.0

    def reference(self) -> np.ndarray:
        """The dense reference ``K`` (SciPy's CARE on the projected model), velocity coordinates.

        With ``scale = ε ≠ 1`` (``B ~ ε``, ``R ~ 1/ε²``: the edge of stabilisability) the
        equation is solved for ``Y = ε_eff² X``, with ``B̂ R^{-1/2} = ε_eff B₀``: the same
        equation with ``Q`` scaled by ``ε_eff²`` and an input of norm one, which SciPy solves
        accurately where the unscaled one defeats it.

        Returns
        -------
        ndarray, (m, n_v)
            ``R⁻¹ B̂ᵀ X̂ TᵀM``.

        Examples
        --------
        >>> np.round(hard_family()["one-state-unstable"].reference(), 6)   # 1 + √2
        array([[2.414214]])
        """
        s = self.sys
        p = s.projected()
        Rh = np.linalg.cholesky(self.R)
        Bw = np.linalg.solve(Rh, p.B.T).T  # B̂ R^{-1/2}
        eps = np.linalg.norm(Bw, 2) if self.scale != 1.0 else 1.0
        Y = sla.solve_continuous_are(p.A, Bw / eps, eps**2 * (p.C.T @ self.Qy @ p.C), np.eye(s.ninputs))
        X = Y / eps**2
        return np.linalg.solve(self.R, p.B.T @ X) @ (s.M @ p.T).T


def ode(A, B, C, M=None) -> DescriptorSystem:
    """The ODE ``M x' = A x + B u``, ``y = C x`` (``M = I`` by default) as a :class:`DescriptorSystem`.

    Parameters
    ----------
    A, B, C : array_like
        The matrices (dense).
    M : sparse matrix, optional
        SPD mass matrix (default the identity).

    Returns
    -------
    DescriptorSystem
        ``G`` with no columns.

    Examples
    --------
    >>> ode([[1.0]], [[1.0]], [[1.0]]).nstates
    1
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[0]
    M = sp.identity(n, format="csr") if M is None else M
    return DescriptorSystem(M, A, np.zeros((n, 0)), np.atleast_2d(B), np.atleast_2d(C))


def double_integrator() -> DescriptorSystem:
    """``x'' = u``, position measured: ``A = [[0, 1], [0, 0]]`` (a double eigenvalue 0, one Jordan block).

    Returns
    -------
    DescriptorSystem
        Two states, one input, one output.

    Examples
    --------
    >>> double_integrator().A.toarray()
    array([[0., 1.],
           [0., 0.]])
    """
    return ode([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]])


def _similar(D: np.ndarray, rng, spread: float = 3.0) -> np.ndarray:
    """``V D V⁻¹`` for a random ``V`` with singular values in ``[1, spread]``."""
    n = D.shape[0]
    Q1, _ = np.linalg.qr(rng.standard_normal((n, n)))
    Q2, _ = np.linalg.qr(rng.standard_normal((n, n)))
    V = (Q1 * np.geomspace(1.0, spread, n)) @ Q2
    return V @ D @ np.linalg.inv(V)


def _oscillators(freqs, damping=0.0) -> np.ndarray:
    blocks = [np.array([[-damping, w], [-w, -damping]]) for w in freqs]
    return np.block([[blocks[i] if i == j else np.zeros((2, 2)) for j in range(len(blocks))]
                     for i in range(len(blocks))])


def _periodic_laplacian(n: int) -> np.ndarray:
    L = -2.0 * np.eye(n) + np.eye(n, k=1) + np.eye(n, k=-1)
    L[0, -1] = L[-1, 0] = 1.0
    return L * n**2 / (4 * np.pi**2)


def _random_small(n: int, seed: int) -> HardCase:
    """A random ``n``-state system in the manner of python-control's tests (Gaussian ``A``, ``B``, ``C``)."""
    rng = np.random.default_rng(seed)
    A, B, C = rng.standard_normal((n, n)), rng.standard_normal((n, 2)), rng.standard_normal((2, n))
    return HardCase(ode(A, B, C), np.eye(2), np.eye(2), f"random {n} states, Gaussian A (python-control's tests)")


def _mtx_without_hints() -> HardCase:
    import tempfile

    from .io import load_mtx, save_mtx
    from .synthetic import random_index2

    sys0 = random_index2(120, 25, unstable=[0.3, 0.05 + 2.5j], seed=11)
    with tempfile.TemporaryDirectory() as tmp:
        save_mtx(sys0, f"{tmp}/plant")
        sys1 = load_mtx(f"{tmp}/plant")
    return HardCase(sys1, np.eye(sys1.noutputs), np.eye(sys1.ninputs),
                    "index-2 system read back from Matrix Market files, no search hints")


def hard_family() -> dict[str, HardCase]:
    """The family: name → :class:`HardCase`, deterministic.

    Returns
    -------
    dict
        Nineteen members; the notes say what each exercises.

    Examples
    --------
    >>> fam = hard_family()
    >>> fam["double-integrator"].sys.nstates, fam["one-state-unstable"].sys.nstates
    (2, 1)
    """
    rng = np.random.default_rng(36)
    zero19 = np.diag(np.r_[np.zeros(19), -np.linspace(1.0, 3.0, 11)])
    nil = np.eye(6, k=1)
    near0 = _similar(np.diag(np.r_[1e-7, -1e-7, -np.linspace(0.5, 3.0, 8)]), rng)
    axis = np.block([[_oscillators([1.0, 2.5]), np.zeros((4, 4))], [np.zeros((4, 4)), -np.diag([1.0, 2, 3, 4])]])
    lap = _periodic_laplacian(24)
    # A weakly damped oscillator that the output sees and the input does not reach: the
    # Hamiltonian keeps its eigenvalues -1e-13 ± 3i, a hair from the imaginary axis; X is about
    # 1/(2e-13) there and as sensitive, while K does not depend on it.
    hidden = np.block([[_oscillators([3.0], damping=1e-13), np.zeros((2, 3))],
                       [np.zeros((3, 2)), np.array([[0.5, 1.0, 0.0], [0.0, -1.0, 1.0], [0.0, 0.0, -2.0]])]])
    M2 = sp.csr_matrix(np.array([[2.0, 1.0], [1.0, 2.0]]))
    two = np.array([[1.0, 2.0], [0.5, -1.0]])
    return {
        "double-integrator": HardCase(double_integrator(), np.eye(1), np.eye(1), "A = [[0, 1], [0, 0]]"),
        "zero-eigenvalue-x19": HardCase(ode(zero19, rng.standard_normal((30, 19)), rng.standard_normal((19, 30))),
                                        np.eye(19), np.eye(19), "19 integrators beside 11 stable modes"),
        "nilpotent-chain": HardCase(ode(nil, np.eye(6)[:, [5]], np.eye(6)[[0]]), np.eye(1), np.eye(1),
                                    "A a single 6 × 6 Jordan block at 0"),
        "eigenvalues-1e-7": HardCase(ode(near0, rng.standard_normal((10, 2)), rng.standard_normal((2, 10))),
                                     np.eye(2), np.eye(2), "eigenvalues ±1e-7 of A"),
        "imaginary-axis": HardCase(ode(axis, rng.standard_normal((8, 2)), rng.standard_normal((2, 8))),
                                   np.eye(2), np.eye(2), "undamped oscillators: eigenvalues ±1i, ±2.5i"),
        "periodic-laplacian": HardCase(ode(lap, np.eye(24)[:, [0, 12]], np.eye(24)[[6, 18]]), np.eye(2), np.eye(2),
                                       "1D periodic Laplacian: a zero eigenvalue, symmetric A"),
        "hamiltonian-near-axis": HardCase(ode(hidden, [[0.0], [0.0], [1.0], [1.0], [1.0]], [[1.0, 0.0, 1.0, 1.0, 1.0]]),
                                          np.eye(1), np.eye(1), "Hamiltonian eigenvalues 1e-13 from the axis"),
        "nearly-unstabilisable": HardCase(ode(_similar(np.diag([0.5, 0.1, -1.0, -2.0]), rng),
                                              1e-6 * rng.standard_normal((4, 2)), rng.standard_normal((2, 4))),
                                          np.eye(2), 1e6 * np.eye(2), "B ~ 1e-6, R = 1e6 I", scale=1e-6),
        "ill-conditioned-R": HardCase(ode(_similar(np.diag([0.8, -0.5, -1.0, -2.0, -3.0]), rng),
                                          rng.standard_normal((5, 2)), rng.standard_normal((2, 5))),
                                      np.eye(2), np.diag([1.0, 1e8]), "R = diag(1, 1e8)"),
        "one-state-unstable": HardCase(ode([[1.0]], [[1.0]], [[1.0]]), np.eye(1), np.eye(1), "x' = x + u"),
        "one-state-stable": HardCase(ode([[-2.0]], [[1.0]], [[1.0]]), np.eye(1), np.eye(1), "x' = -2x + u",
                                     stable=True),
        "two-state": HardCase(ode(two, [[0.0], [1.0]], [[1.0, 0.0]]), np.eye(1), np.eye(1), "an unstable 2-state"),
        "two-state-stable": HardCase(ode([[-1.0, 3.0], [0.0, -2.0]], [[0.0], [1.0]], [[1.0, 1.0]]), np.eye(1),
                                     np.eye(1), "a stable non-normal 2-state", stable=True),
        "mass-non-diagonal": HardCase(ode(two, [[0.0], [1.0]], [[1.0, 0.0]], M=M2), np.eye(1), np.eye(1),
                                      "M = [[2, 1], [1, 2]]"),
        "mass-non-diagonal-half": HardCase(ode(two, [[0.0], [1.0]], [[1.0, 0.0]],
                                               M=sp.csr_matrix([[1.0, 0.5], [0.5, 1.0]])), np.eye(1), np.eye(1),
                                           "M = [[1, .5], [.5, 1]]"),
        "random-4": _random_small(4, 1),
        "random-6": _random_small(6, 2),
        "random-8": _random_small(8, 3),
        "mtx-without-hints": _mtx_without_hints(),
    }
