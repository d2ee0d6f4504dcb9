"""The names of the choices the solvers offer, as plain data (no imports: the command line's ``--help`` reads them).

:mod:`descriptorlqr.equations.options` validates the solvers' options against these names,
:mod:`descriptorlqr.linalg.backends` the backend, and :mod:`descriptorlqr.cli` and
:mod:`descriptorlqr.sweep` offer them as their choices.
"""

__all__ = ["METHODS", "DENSE_SOLVERS", "BACKENDS", "SHIFT_STRATEGIES", "DEFAULT_SHIFTS", "FORCING_RULES",
           "ADI_TOLERANCES", "FACTOR_CHOICES", "ON_FAILURE"]

#: ``lqr(method=...)``: ``'auto'`` chooses among the other three.
METHODS = ("auto", "newton-adi", "radi", "dense")
#: python-control's ``method`` names, also taken by ``lqr``: the dense method, started by that CARE solver.
DENSE_SOLVERS = ("slycot", "scipy")
#: Sparse direct solvers of the built-in operators; ``'auto'`` prefers PARDISO and never chooses PETSc.
BACKENDS = ("auto", "pardiso", "superlu", "petsc")
#: Shift strategies of each iterative method (besides ``'auto'`` and an array of shifts).
SHIFT_STRATEGIES = {"newton-adi": ("penzl", "projection"), "radi": ("cached-hamiltonian", "penzl", "hamiltonian")}
#: What ``shifts='auto'`` means for each iterative method.
DEFAULT_SHIFTS = {"newton-adi": "penzl", "radi": "cached-hamiltonian"}
#: Inexact Newton's forcing rules (``adi_tol=``), fastest-converging last.
FORCING_RULES = ("linear", "superlinear", "quadratic")
#: The names ``adi_tol`` takes besides a number in (0, 1): exact Newton, or a forcing rule.
ADI_TOLERANCES = ("exact", *FORCING_RULES)
#: ``factor=``: keep the low-rank factor (``True``), keep only ``K`` (``False``), or RADI's default.
FACTOR_CHOICES = ("auto", True, False)
#: ``on_failure=``: what an uncertified result does.
ON_FAILURE = ("raise", "warn")
