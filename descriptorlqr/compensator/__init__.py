"""LQG output feedback: a Kalman observer driven by the probe outputs, feeding ``u = −K x̂``.

:mod:`~descriptorlqr.compensator.full` has the full-order compensator and :func:`lqg`,
:mod:`~descriptorlqr.compensator.reduced` the reduced ones of LQG balanced truncation,
:mod:`~descriptorlqr.compensator.stepping` how both are stepped in time (BDF2, the new
measurement implicit in the simulation's step), :mod:`~descriptorlqr.compensator.dense_loop`
their python-control systems.

Sign convention (that of ``control.feedback``): a compensator's ``statespace()`` is the transfer
function ``K(s)`` from the plant's measured outputs to its inputs with ``u = −K(s) y``, so
``control.feedback(sys.to_statespace(), comp.statespace())`` (default ``sign=-1``) is the closed
loop, also returned by ``comp.closed_loop(sys)``.  In the projected model of
:meth:`~descriptorlqr.DescriptorSystem.projected` (``z = T x``, ``x = TᵀM z``) the gains are
``K̂ = K T`` (``K = K̂ TᵀM``) and ``L̂ = Tᵀ L``: ``L`` is a force like the columns of ``B``
(``B̂ = TᵀB``, ``L = M T L̂``), not a velocity, so it is not ``TᵀM L``.
"""

from .full import LQGCompensator, lqg
from .reduced import ReducedCompensator, reduce_lqg

__all__ = ["LQGCompensator", "ReducedCompensator", "lqg", "reduce_lqg"]
