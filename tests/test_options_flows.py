"""The flow entry points and the simulation: every keyword used (or passed on to where it is used).

As ``tests/test_options.py`` for the solvers: ``von_karman`` and ``cylinder`` pass their keywords to
``build_flow_model`` (checked by a spy, no mesh), one level-0 build shows each keyword of
``build_flow_model`` at work, and short level-0 simulations show each keyword of ``simulate``.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import descriptorlqr as dl
from descriptorlqr.flows import cylinder as cylinder_module
from descriptorlqr.flows import von_karman as von_karman_module
from descriptorlqr.flows.simulate import simulate
from descriptorlqr.linalg.backends import available_backends


class _Passed(Exception):
    """Raised by the spy with what reached ``build_flow_model``."""


def _spy(*args, **kwargs):
    raise _Passed(args, kwargs)


#: A non-default value of each keyword of the built-in geometries, and what reaches the builder.
GEOMETRY_KEYWORDS = {"backend": "superlu", "memory_budget": 2**20, "steady_tol": 1e-9, "progress": True}


@pytest.mark.parametrize("module, entry", [(von_karman_module, dl.von_karman), (cylinder_module, dl.cylinder)])
def test_the_built_in_geometries_pass_every_keyword_on(monkeypatch, module, entry):
    keywords = [n for n, p in inspect.signature(entry).parameters.items() if p.kind is p.KEYWORD_ONLY]
    assert set(keywords) == set(GEOMETRY_KEYWORDS), "a keyword without a check here"
    monkeypatch.setattr(module, "build_flow_model", _spy)
    with pytest.raises(_Passed) as passed:
        entry(level=0, Re=123.0, **GEOMETRY_KEYWORDS)
    args, kwargs = passed.value.args
    assert args[1] == 123.0 and kwargs["level"] == 0
    assert {k: kwargs[k] for k in GEOMETRY_KEYWORDS} == GEOMETRY_KEYWORDS
    with pytest.raises(dl.ControlArgument, match="unknown geometry parameter"):  # **geometry: a field or refused
        entry(level=0, lenght=3.0)


def test_build_flow_model_uses_every_keyword(capsys):
    from descriptorlqr.flows.geometry import channel_source, geometry_for_level

    setup = dl.FlowSetup(channel_source(geometry_for_level(0)), inflow={"inflow": dl.Parabolic(1.0)},
                         walls=("walls", "obstacle"), controls={"feed1": dl.Parabolic(), "feed2": dl.Parabolic()},
                         outflow=("outflow",), probes="probes", obstacle=("obstacle",), name="channel")
    backend = next((b for b in available_backends() if b == "pardiso"), "superlu")  # level 0 defaults to SuperLU
    model = dl.build_flow_model(setup, 90.0, level=0, backend=backend, memory_budget=2**28, steady_tol=1e-12,
                                progress=True)
    assert model.Re == 90.0 and model.level == 0 and model.summary().startswith("channel level 0")
    assert model.sys.operator.backend == backend and model.sys.operator.memory_budget == 2**28
    assert model.steady.residual <= 1e-12
    assert "phase" in capsys.readouterr().err  # the bar over the phases
    keywords = set(inspect.signature(dl.build_flow_model).parameters) - {"setup"}
    assert keywords == {"Re", "level", "backend", "memory_budget", "steady_tol", "progress"}


@pytest.fixture(scope="module")
def model():
    return dl.von_karman(level=0, Re=300.0)


def _run(model, **kw):
    kw.setdefault("T", 0.1)
    kw.setdefault("dt", 0.05)
    return simulate(model, **kw)


def check_K(model, tmp_path, capsys, monkeypatch):
    K = model.sys.lqr(lam=1.0).K
    assert not np.allclose(_run(model, K=K).u, 0.0) and np.allclose(_run(model).u, 0.0)


def check_T(model, tmp_path, capsys, monkeypatch):
    assert _run(model, T=0.2).t[-1] == pytest.approx(0.2)


def check_dt(model, tmp_path, capsys, monkeypatch):
    assert _run(model, dt=0.025).meta["dt"] == 0.025


def check_z0(model, tmp_path, capsys, monkeypatch):
    z0 = np.zeros(model.free.size)
    assert np.allclose(_run(model, z0=z0).y, 0.0)  # the steady state stays


def check_record_every(model, tmp_path, capsys, monkeypatch):
    assert len(_run(model, T=0.2, record_every=2).t) == 3


def check_snapshot_times(model, tmp_path, capsys, monkeypatch):
    assert sorted(_run(model, snapshot_times=[0.05]).snapshots) == [0.05]


def check_checkpoint(model, tmp_path, capsys, monkeypatch):
    path = tmp_path / "run.npz"
    _run(model, checkpoint=path, checkpoint_every=1)
    assert path.exists()


def check_checkpoint_every(model, tmp_path, capsys, monkeypatch):
    path = tmp_path / "rare.npz"
    _run(model, checkpoint=path, checkpoint_every=1000)  # never due in two steps
    assert not path.exists()


def check_progress(model, tmp_path, capsys, monkeypatch):
    _run(model, progress=True)
    assert "simulate level 0" in capsys.readouterr().err  # the bar's label


def check_backend(model, tmp_path, capsys, monkeypatch):
    from descriptorlqr.flows.simulate import step_matrix

    used = []
    real = step_matrix.factorize

    def spy(matrix, backend="auto"):
        used.append(backend)
        return real(matrix, backend)

    monkeypatch.setattr(step_matrix, "factorize", spy)
    _run(model, backend="superlu")
    assert used and set(used) == {"superlu"}


def check_scheme(model, tmp_path, capsys, monkeypatch):
    assert _run(model, scheme="imex", dt=0.01).meta["scheme"] == "imex"


def check_observe(model, tmp_path, capsys, monkeypatch):
    assert _run(model, observe=lambda t, v, p, dvdt: p[:2]).observed.shape == (3, 2)


CHECKS = {name.removeprefix("check_"): func for name, func in dict(globals()).items() if name.startswith("check_")}


def test_every_keyword_of_simulate_has_a_check():
    keywords = [n for n in inspect.signature(simulate).parameters if n != "model"]
    assert sorted(keywords) == sorted(CHECKS)


@pytest.mark.parametrize("check", sorted(CHECKS))
def test_a_keyword_of_simulate_is_used(check, model, tmp_path, capsys, monkeypatch):
    CHECKS[check](model, tmp_path, capsys, monkeypatch)
