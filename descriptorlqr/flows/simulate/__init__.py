"""Nonlinear closed-loop Navier–Stokes simulation with boundary feedback (section 4.5).

The perturbation ``z = v − w`` of the steady flow obeys, on the model's Taylor–Hood mesh,

    M z' = A z + D p − N(z),   Dᵀ z = 0,   z = Σ uᵢ qᵢ on Γ_feed,i (zero on the other Dirichlet parts),

with ``A = −(S/Re + K(w) + R(w))`` and ``N(z) = ∫ (z·∇)z · φ`` — exactly the Navier–Stokes
equations (4.1) rewritten around ``w``.  Time stepping is BDF2 (BDF1 for the first step) with
the Oseen operator about ``w`` implicit; two treatments of ``N`` are selectable:

``scheme='semi-implicit'`` (default)
    Linearly implicit: the convection of the perturbation is linearised about the extrapolation
    ``z* = 2zⁿ − zⁿ⁻¹``, ``N ≈ (z*·∇) zⁿ⁺¹``, which differs from ``N(zⁿ⁺¹)`` by ``O(dt²)``, so
    the scheme stays second order and solves the same discrete Navier–Stokes equations as the
    IMEX one, without its convective step limit.  The step matrix ``F0 + E(z*)`` changes every
    step; it is not factorised but solved by flexible GMRES right-preconditioned by the one
    factorisation of the step matrix ``F0`` about ``w`` (:class:`FrozenConvection` applies
    ``E(z*)`` matrix-free).  When a step needs more than :data:`REFACTOR_ITERATIONS`
    iterations and more than the mean cost per step since the last factorisation (which counts
    as :data:`FACTORISATION_COST` iterations), the step matrix is factorised anew about
    ``w + z*`` of the next step and used as the preconditioner from then on; a step that GMRES
    does not solve in :data:`GMRES_MAXITER` iterations is solved with a factorisation of its own
    matrix.  ``result.meta`` counts the iterations and refactorisations.  The dt is limited by
    accuracy, not by stability (``docs/benchmarks.md``, "Time stepping").
``scheme='imex'``
    ``N`` extrapolated explicitly (``N(2zⁿ − zⁿ⁻¹)``): one constant saddle-point matrix is
    factorised once and each step is one solve, but ``dt`` is bounded by a convective CFL
    condition on the perturbation: :func:`convective_step_limit` gives the bound of each mesh,
    and :func:`simulate` warns above it.

The feedback ``u = −K z_free`` (``z_free`` the free velocity DOFs, i.e. ``u = −K (v − w)``,
exact for Riccati feedbacks since ``K Πᵀ = K``, see :mod:`descriptorlqr.flows.model`) is
implicit in both schemes: the control is an unknown of the step's linear system
(``[[F, g], [K, I]]`` with ``g`` the coupling of the boundary data), solved exactly by the
factorisation, the precomputed response ``Phi`` to unit boundary data and a 2x2 system — the
preconditioner of the semi-implicit GMRES is that same solve, so the control is part of the
iteration.  Output-feedback controllers set the control of the next step from the measured
output of the current one.

The package, by job: :mod:`.api` (:func:`simulate`: argument checks, set-up) → :mod:`.loop`
(the steps: controller, scheme, blow-up check, recording, progress, checkpoints) →
:mod:`.steppers` (the schemes, ``first_step``/``step`` returning the next ``FlowState``) →
:mod:`.step_matrix` (the factorised BDF step) and :mod:`.fgmres`; :mod:`.convection` (the
matrix-free convection), :mod:`.recorder` (what a run keeps, its :class:`SimulationResult`),
:mod:`.resume` (checkpoints through :mod:`descriptorlqr.checkpoint`), :mod:`.step_limits`
(:func:`convective_step_limit`, the Courant number of a run), :mod:`.accuracy` (BDF2's local error
estimated from the states: whether ``dt`` resolves the run), :mod:`.perturbation` (the default
initial condition), :mod:`.result`.  The scheme names and default steps are in
:mod:`descriptorlqr.flows.schemes`, which the command line reads without importing this package.
"""

from ..schemes import DEFAULT_STEP, SCHEMES, default_step
from .api import simulate
from .convection import ConvectionEvaluator, FrozenConvection
from .perturbation import initial_perturbation
from .result import SimulationError, SimulationResult
from .step_limits import CONVECTIVE_CFL as CONVECTIVE_CFL
from .step_limits import RESOLVED_COURANT as RESOLVED_COURANT
from .step_limits import convective_step_limit
from .step_limits import shortest_edge as shortest_edge
from .steppers import FACTORISATION_COST as FACTORISATION_COST
from .steppers import GMRES_MAXITER as GMRES_MAXITER
from .steppers import GMRES_RTOL as GMRES_RTOL
from .steppers import REFACTOR_ITERATIONS as REFACTOR_ITERATIONS

# the public API; the constants and shortest_edge imported ``as`` themselves are importable here too
__all__ = ["SimulationResult", "SimulationError", "simulate", "initial_perturbation", "ConvectionEvaluator",
           "FrozenConvection", "convective_step_limit", "SCHEMES", "DEFAULT_STEP", "default_step"]
