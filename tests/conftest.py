"""Shared fixtures: level-0 models (the coarse wake-resolving mesh) built once per session."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from descriptorlqr import von_karman
from descriptorlqr.equations.dense import lqr_dense


@functools.cache
def level0(Re: float):
    return von_karman(level=0, Re=Re)


@functools.cache
def level0_dense(Re: float, lam: float):
    """python-control's LQR of the projected level-0 model: ``(K, X̂, E)`` (about 20 s each, so once)."""
    return lqr_dense(level0(Re).sys, lam)


@pytest.fixture(scope="session")
def model_factory():
    """``model_factory(Re)`` returns the cached level-0 model at that Reynolds number."""
    return level0


@pytest.fixture(scope="session")
def dense_factory():
    """``dense_factory(Re, lam)`` returns the cached dense LQR ``(K, X̂, E)`` of the level-0 model."""
    return level0_dense


@pytest.fixture()
def rng():
    return np.random.default_rng(1234)


def _write_msh(geo, msh):
    """Mesh the ``.geo`` file with gmsh (without the user's configuration files) and write it to ``msh``."""
    import gmsh

    gmsh.initialize(readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(geo))
        gmsh.model.mesh.generate(2)
        gmsh.write(str(msh))
    finally:
        gmsh.finalize()
    return msh


@pytest.fixture(scope="session")
def write_msh():
    """``write_msh(geo, msh)`` meshes a ``.geo`` file with gmsh and writes the ``.msh`` file."""
    return _write_msh
