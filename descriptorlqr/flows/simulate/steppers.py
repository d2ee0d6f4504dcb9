"""The two time-stepping schemes as steppers: BDF1 first, BDF2 after, the Oseen operator about ``w`` implicit.

A stepper advances a :class:`FlowState` by one step, ``first_step(now, control)`` from the
initial state and ``step(now, before, control)`` after it, and returns the new state.
``control`` is the boundary control an output-feedback controller set for the step from the past
(``None``: no controller); state feedback, and a controller's direct part ``G zⁿ⁺¹``
(:mod:`~descriptorlqr.flows.simulate.controllers`), are part of the step matrix
(``u = control − K z``).  The schemes differ in the convection ``N(z)`` of the perturbation:
:class:`SemiImplicitStepper` linearises it about the extrapolation ``z* = 2zⁿ − zⁿ⁻¹`` and solves
by flexible GMRES, :class:`ImexStepper` evaluates it at ``z*`` explicitly and solves once.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import partial

import numpy as np

from .convection import ConvectionEvaluator, FrozenConvection
from .fgmres import fgmres
from .step_matrix import FlowOperators, StepMatrix

__all__ = ["FlowState", "BDFStepper", "SemiImplicitStepper", "ImexStepper", "STEPPERS", "GmresCounts",
           "FactorisationCycle", "GMRES_RTOL", "GMRES_MAXITER", "REFACTOR_ITERATIONS", "FACTORISATION_COST"]

#: Relative residual ``‖b − F x‖ / ‖b‖`` at which the semi-implicit GMRES stops: far below the
#: time-stepping error, with markedly fewer iterations than ``1e-8``.
GMRES_RTOL = 1e-6
#: Iterations after which GMRES gives up on a step: the step matrix is factorised and the step solved exactly.
GMRES_MAXITER = 30
#: A step that needs at most this many iterations never makes the next one refactorise its preconditioner.
REFACTOR_ITERATIONS = 4
#: What a factorisation of the step matrix (assembly, factorisation, response to the boundary data)
#: costs, counted in GMRES iterations.
FACTORISATION_COST = 20


@dataclass(frozen=True)
class FlowState:
    """The perturbation at one time step.

    Parameters
    ----------
    step : int
        The step number (time ``step · dt``).
    z : ndarray
        The perturbation velocity ``v − w`` at the free DOFs.
    u : ndarray
        The boundary control.
    p : ndarray, optional
        The perturbation pressure ``p'`` on all pressure DOFs (``None`` where no step computed it).
    """

    step: int
    z: np.ndarray
    u: np.ndarray
    p: np.ndarray | None = None


class BDFStepper(ABC):
    """What both schemes share: the two step matrices, the BDF history terms, the control of the new state.

    Parameters
    ----------
    model : FlowModel
        The flow.
    ops : FlowOperators
        Its operators under the run's state feedback.
    dt : float
        The step.
    first_ops : FlowOperators, optional
        The operators of the first (BDF1) step, if its feedback differs (a compensator's direct
        part, :mod:`~descriptorlqr.flows.simulate.controllers`); default ``ops``.
    """

    #: the initial guesses a checkpoint keeps (the semi-implicit scheme's last solutions)
    guesses: list | tuple = ()

    def __init__(self, model, ops: FlowOperators, dt: float, first_ops: FlowOperators | None = None):
        self.model, self.ops, self.dt = model, ops, dt
        self.convection = ConvectionEvaluator(model.fe.velocity)
        self.bdf2 = StepMatrix(1.5 / dt, ops)
        self.start = StepMatrix(1.0 / dt, ops if first_ops is None else first_ops)  # BDF1: the first step only

    def first_step(self, now: FlowState, control: np.ndarray | None) -> FlowState:
        """BDF1 from the initial state ``now``, with the extrapolation ``z* = zⁿ``."""
        v_n = self.model.full_velocity(now.z, now.u)
        return self._advance(now, self.start, v_n, self.ops.M_rows @ v_n / self.dt, control)

    def step(self, now: FlowState, before: FlowState, control: np.ndarray | None) -> FlowState:
        """BDF2 from ``now`` and ``before``, with the extrapolation ``z* = 2zⁿ − zⁿ⁻¹``."""
        v_n = self.model.full_velocity(now.z, now.u)
        v_o = self.model.full_velocity(before.z, before.u)
        history = self.ops.M_rows @ (2.0 * v_n - 0.5 * v_o) / self.dt
        return self._advance(now, self.bdf2, 2.0 * v_n - v_o, history, control)

    def rate(self, new: FlowState, now: FlowState, before: FlowState | None) -> np.ndarray:
        """The scheme's time derivative of the velocity at ``new`` on all DOFs (``before=None``: after BDF1)."""
        v_new, v_n = self.model.full_velocity(new.z, new.u), self.model.full_velocity(now.z, now.u)
        if before is None:
            return (v_new - v_n) / self.dt
        return (1.5 * v_new - 2.0 * v_n + 0.5 * self.model.full_velocity(before.z, before.u)) / self.dt

    def _advance(self, now: FlowState, matrix: StepMatrix, zstar: np.ndarray, history: np.ndarray,
                 control: np.ndarray | None) -> FlowState:
        x = self._solve(matrix, zstar, history, control)
        ops = matrix.ops  # the first step's feedback may be its own
        z = x[:ops.n]
        u = control if control is not None else np.zeros(ops.n_inputs)
        if ops.K is not None:
            u = u - ops.K @ z
        return FlowState(now.step + 1, z, u, x[ops.n:])

    @abstractmethod
    def _solve(self, matrix: StepMatrix, zstar: np.ndarray, history: np.ndarray,
               control: np.ndarray | None) -> np.ndarray:
        """``(z, p')`` of the step from the extrapolated velocity ``zstar`` and the BDF history ``history``."""

    def resume(self, zref: np.ndarray | None, guesses: list) -> None:
        """Continue a run: its BDF2 step matrix factorised about ``zref`` (``None``: about ``w``) and its guesses."""
        if zref is not None:
            self.bdf2.refactor(zref)

    def meta(self) -> dict:
        """What the run's ``meta`` records of the scheme."""
        return {}


class ImexStepper(BDFStepper):
    """``N`` extrapolated explicitly, ``N(2zⁿ − zⁿ⁻¹)``: one factorisation and one solve per step.

    Parameters as :class:`BDFStepper`.
    """

    def _solve(self, matrix: StepMatrix, zstar: np.ndarray, history: np.ndarray,
               control: np.ndarray | None) -> np.ndarray:
        b = np.concatenate([history - self.convection(zstar)[self.ops.free], np.zeros(self.ops.n_pressure)])
        if control is not None:
            b -= matrix.boundary(control, None)
        return matrix.solve(b)


@dataclass
class GmresCounts:
    """The GMRES work of a semi-implicit run, as ``meta`` records it."""

    iterations: int = 0
    max_iterations: int = 0
    refactorisations: int = 0
    exact_steps: int = 0

    def meta(self) -> dict:
        """The counts under their ``meta`` names."""
        return {"gmres_iterations": self.iterations, "gmres_max_iterations": self.max_iterations,
                "refactorisations": self.refactorisations, "exact_steps": self.exact_steps}


@dataclass
class FactorisationCycle:
    """BDF2 steps and GMRES iterations since the preconditioner was last factorised."""

    steps: int = 0
    iterations: int = 0

    def refactor_next(self, iterations: int) -> bool:
        """Count a step; whether the next one should refactorise.

        Refactorise when this step's iterations exceed the mean cost per step since the last
        factorisation (counted as :data:`FACTORISATION_COST` iterations): that minimises the
        mean cost per step.
        """
        self.steps += 1
        self.iterations += iterations
        return iterations > max(REFACTOR_ITERATIONS, (FACTORISATION_COST + self.iterations) / self.steps)


class SemiImplicitStepper(BDFStepper):
    """``N ≈ (z*·∇) zⁿ⁺¹`` implicit: flexible GMRES preconditioned by a factorised step matrix.

    The step matrix ``F0 + E(z*)`` changes every step; GMRES applies it matrix-free and is
    preconditioned by the exact solve of the factorised one about ``w`` (or about ``w + z*`` of
    an earlier step, after a refactorisation).  Its initial guess extrapolates the last two
    solutions.  Parameters as :class:`BDFStepper`.
    """

    def __init__(self, model, ops: FlowOperators, dt: float, first_ops: FlowOperators | None = None):
        super().__init__(model, ops, dt, first_ops)
        self.counts = GmresCounts()
        self.cycle = FactorisationCycle()
        self.refactor_pending = False
        self.guesses: list = []  # the last two solutions (z, p')

    def _solve(self, matrix: StepMatrix, zstar: np.ndarray, history: np.ndarray,
               control: np.ndarray | None) -> np.ndarray:
        if self.refactor_pending and matrix is self.bdf2:
            self._refactor(matrix, zstar)
            self.refactor_pending = False
        frozen = FrozenConvection(self.convection, zstar)
        b = np.concatenate([history, np.zeros(self.ops.n_pressure)])
        if control is not None:
            b -= matrix.boundary(control, frozen)
        apply = partial(matrix.apply, frozen=frozen)
        x, its, ok = fgmres(apply, matrix.solve, b, GMRES_RTOL, GMRES_MAXITER, self._guess())
        if not ok:  # the preconditioner is too far off: factorise this step's matrix and solve exactly
            self._refactor(matrix, zstar)
            self.counts.exact_steps += 1
            x, more, _ = fgmres(apply, matrix.solve, b, GMRES_RTOL, GMRES_MAXITER)
            its += more
        elif matrix is self.bdf2:
            self.refactor_pending = self.cycle.refactor_next(its)
        self.guesses = [*self.guesses[-1:], x]
        self.counts.iterations += its
        self.counts.max_iterations = max(self.counts.max_iterations, its)
        return x

    def _guess(self) -> np.ndarray | None:
        g = self.guesses
        return 2.0 * g[1] - g[0] if len(g) == 2 else g[0] if g else None

    def _refactor(self, matrix: StepMatrix, zstar: np.ndarray) -> None:
        matrix.refactor(zstar)
        self.counts.refactorisations += 1
        if matrix is self.bdf2:
            self.cycle = FactorisationCycle()

    def resume(self, zref: np.ndarray | None, guesses: list) -> None:
        super().resume(zref, guesses)
        self.guesses = list(guesses)

    def meta(self) -> dict:
        return self.counts.meta()


#: The stepper of each scheme name of :data:`~descriptorlqr.flows.schemes.SCHEMES`.
STEPPERS = {"semi-implicit": SemiImplicitStepper, "imex": ImexStepper}
