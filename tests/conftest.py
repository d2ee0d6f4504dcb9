"""Shared fixtures: level-0 models (the coarse wake-resolving mesh) built once per session."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from descriptorlqr import von_karman


@functools.cache
def level0(Re: float):
    return von_karman(level=0, Re=Re)


@pytest.fixture(scope="session")
def model_factory():
    """``model_factory(Re)`` returns the cached level-0 model at that Reynolds number."""
    return level0


@pytest.fixture()
def rng():
    return np.random.default_rng(1234)
