"""A compensator and its loop with a plant as dense python-control systems (small plants)."""

from __future__ import annotations

import numpy as np

from ..errors import ControlDimension

__all__ = ["compensator_statespace", "closed_loop_statespace", "check_sizes"]


def check_sizes(plant, n_r: int, n_a: int) -> None:
    """Refuse a plant whose inputs and outputs are not a compensator's ``n_r`` outputs and ``n_a`` inputs.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> check_sizes(random_ode(5, seed=0), 2, 3)   # random_ode has 2 inputs and 3 outputs
    """
    if (plant.ninputs, plant.noutputs) != (n_r, n_a):
        raise ControlDimension(f"the plant has {plant.ninputs} inputs and {plant.noutputs} outputs, the compensator "
                               f"{n_r} outputs and {n_a} inputs: they must match")


def compensator_statespace(A: np.ndarray, B: np.ndarray, C: np.ndarray):
    """``control.StateSpace(A, B, C, 0)`` of a compensator: inputs ``y[j]``, outputs ``u[i]``, states ``xc[k]``."""
    import control

    return control.StateSpace(A, B, C, np.zeros((C.shape[0], B.shape[1])),
                              inputs=[f"y[{j}]" for j in range(B.shape[1])],
                              outputs=[f"u[{i}]" for i in range(C.shape[0])],
                              states=[f"xc[{k}]" for k in range(A.shape[0])])


def closed_loop_statespace(plant, comp, max_states: int):
    """``control.feedback`` of the projected plant and a compensator's ``StateSpace`` (``u = −K(s) y``)."""
    import control

    check_sizes(plant, comp.noutputs, comp.ninputs)
    ss = plant.to_statespace(max_states)
    loop = control.feedback(ss, comp)
    loop.set_states(ss.state_labels + comp.state_labels)  # feedback() renumbers them all x[i]
    return loop
