"""The built-in flow models by name, with the defaults of the command line and the demo.

A module without numerical imports, so that ``descriptorlqr --help`` stays fast: the builder is
imported only when a model is made (:func:`build`).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

__all__ = ["ModelDefaults", "MODELS", "build"]


@dataclass(frozen=True)
class ModelDefaults:
    """A built-in model and the defaults of its command-line runs.

    Parameters
    ----------
    builder : str
        ``module:function`` that builds it as ``function(level=, Re=, backend=)``.
    level, Re, lam : int, float, float
        Default level, Reynolds number and output weight.
    T_demo, T_simulate : float
        Simulated time of ``descriptorlqr demo`` and ``descriptorlqr simulate``.
    snapshot, frame : float
        Time of the demo's snapshot figure and the time between animation frames.
    scheme : str
        Default time stepping of ``demo`` and ``simulate`` (a name of
        :data:`~descriptorlqr.flows.schemes.SCHEMES`).

    Examples
    --------
    >>> MODELS["cylinder"].Re
    100.0
    """

    builder: str
    level: int
    Re: float
    lam: float
    T_demo: float
    T_simulate: float
    snapshot: float
    frame: float
    scheme: str = "semi-implicit"


#: The models of ``--model``: the paper's vortex street (Figure 13 at t = 25) and the DFG cylinder
#: at Re 100 (shedding period 0.33 s; the uncontrolled flow saturates within about 4 s).  Both
#: step semi-implicit by default: in the cylinder's developed wake the IMEX scheme blows up inside
#: the convective limit computed from the steady flow (``docs/benchmarks.md``, time stepping).
MODELS: dict[str, ModelDefaults] = {
    "von-karman": ModelDefaults("descriptorlqr.flows.von_karman:von_karman", level=1, Re=300.0, lam=2.0,
                                T_demo=60.0, T_simulate=40.0, snapshot=25.0, frame=0.25),
    "cylinder": ModelDefaults("descriptorlqr.flows.cylinder:cylinder", level=0, Re=100.0, lam=1.0,
                              T_demo=8.0, T_simulate=5.0, snapshot=6.0, frame=0.04),
}


def build(name: str, **kwargs):
    """Build a model of :data:`MODELS` by name.

    Parameters
    ----------
    name : str
        A key of :data:`MODELS`.
    **kwargs
        Passed to the builder (``level``, ``Re``, ``backend``, ...).

    Returns
    -------
    FlowModel
        The model.

    Raises
    ------
    ValueError
        If ``name`` is not a key of :data:`MODELS`.

    Examples
    --------
    >>> build("von-karman", level=0, Re=100).summary()
    'von Karman level 0, Re=100: n_v=1066, n_p=173, n_r=2, n_a=7'
    """
    if name not in MODELS:
        raise ValueError(f"model must be one of {sorted(MODELS)}, got {name!r}")
    module, function = MODELS[name].builder.split(":")
    return getattr(importlib.import_module(module), function)(**kwargs)
