"""Progress of long operations: a bar when asked or watched, log lines always, nothing shown twice."""

import json
import logging
import os
import subprocess
import sys

import pytest

import descriptorlqr as dl
from descriptorlqr.progress import Progress, residual_digits
from descriptorlqr.synthetic import random_index2


@pytest.fixture(scope="module")
def unstable_dae():
    return random_index2(120, 20, unstable=[0.4], seed=3)


@pytest.mark.parametrize("method", ["radi", "newton-adi"])
def test_a_bar_when_asked_for_with_the_residual_digits(unstable_dae, method, capsys):
    res = dl.lqr(unstable_dae, lam=1.0, method=method, tol=1e-9, progress=True)
    out, err = capsys.readouterr()
    assert out == ""
    label = "RADI" if method == "radi" else "Newton-ADI"
    assert f"{label} · K0" in err and f"{label} · iteration" in err and f"{label} · certificate" in err
    assert "9.0/9.0 digits" in err  # the bar reached the tolerance
    assert res.history.certified_residual <= 1e-9


def test_quiet_unless_asked_but_every_step_is_logged(unstable_dae, capsys, caplog):
    with caplog.at_level(logging.INFO, logger="descriptorlqr"):
        dl.lqr(unstable_dae, lam=1.0, method="newton-adi", tol=1e-9, progress=False)
    assert capsys.readouterr() == ("", "")
    steps = [r for r in caplog.records if r.name == "descriptorlqr.equations.newton" and "rel. residual" in r.message]
    assert len(steps) >= 3 and all(r.levelno == logging.INFO for r in steps)


def test_verbose_prints_the_lines_instead_of_the_bar(unstable_dae, capsys):
    dl.lqr(unstable_dae, lam=1.0, method="radi", tol=1e-9, verbose=True, progress=True)
    out, err = capsys.readouterr()
    assert "RADI:" in out and "K0 from the Bernoulli equation" in out
    assert "digits" not in err  # no bar beside the printed lines


def test_log_lines_are_written_above_a_bar_not_through_it(unstable_dae, capsys):
    """With the application's handler on the root logger, a line during the bar goes through tqdm."""
    root = logging.getLogger()
    handler = logging.StreamHandler(sys.stderr)
    root.addHandler(handler)
    old_level = root.level
    root.setLevel(logging.INFO)
    try:
        dl.lqr(unstable_dae, lam=1.0, method="radi", tol=1e-9, progress=True)
    finally:
        root.removeHandler(handler)
        root.setLevel(old_level)
    err = capsys.readouterr().err
    assert "RADI:" in err and "digits" in err
    assert root.handlers.count(handler) == 0 and all(type(h).__name__ != "_TqdmLoggingHandler" for h in root.handlers)


def test_an_unconfigured_program_prints_nothing():
    """No bar off a terminal, and no log line through logging's last-resort handler."""
    code = ("import json, descriptorlqr as dl\n"
            "from descriptorlqr.synthetic import random_index2\n"
            "r = dl.lqr(random_index2(80, 12, unstable=[0.3], seed=1), lam=1.0, method='radi', tol=1e-8)\n"
            "print(json.dumps(r.history.certified_residual))")
    env = {k: v for k, v in os.environ.items() if not k.startswith("TQDM")}
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert run.returncode == 0 and run.stderr == ""
    assert json.loads(run.stdout) <= 1e-8


def test_simulate_and_the_model_build_show_their_bars(capsys):
    from descriptorlqr.flows.simulate import simulate

    model = dl.von_karman(level=0, Re=60, progress=True)
    simulate(model, T=0.05, dt=0.01, progress=True)
    err = capsys.readouterr().err
    assert "von Karman level 0, Re 60 · steady state, Re 60" in err and "4.0/4.0 phases" in err
    assert "simulate level 0, Re 60" in err and "5/5" in err


def test_progress_rejects_what_is_not_a_switch(unstable_dae):
    with pytest.raises(dl.ControlArgument, match="progress must be None, True or False"):
        dl.lqr(unstable_dae, lam=1.0, method="radi", progress="yes")


def test_the_position_helpers():
    assert residual_digits(1e-10) == pytest.approx(10.0) and residual_digits(3.0) == 0.0
    with Progress("x", 2, logger=logging.getLogger("x"), show=True) as report:
        report.update(5)  # clipped to the total
        assert report.bar.n == 2
