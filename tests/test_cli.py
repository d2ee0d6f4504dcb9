import re

import numpy as np

from descriptorlqr import von_karman
from descriptorlqr.cli import main
from descriptorlqr.io import load_feedback


def test_lqr_command_writes_K(tmp_path, capsys):
    path = tmp_path / "K.mtx"
    rc = main(["lqr", "--level", "0", "--re", "500", "--lam", "1", "--method", "radi", "-o", str(path)])
    out = capsys.readouterr().out
    assert rc == 0
    summary = re.search(r"K0: (\w+); certified relative residual ([0-9.e+-]+); "
                        r"max Re\(closed-loop eigenvalue\) ([0-9.e+-]+)", out)
    assert summary, out
    assert summary.group(1) == "bernoulli" and float(summary.group(2)) <= 1e-10 and float(summary.group(3)) < 0
    K = load_feedback(path)
    model = von_karman(level=0, Re=500.0)
    E = model.sys.eigs(k=6, sigma=0.5 + 3j, K=K)  # the written K stabilises: the shedding modes moved left
    assert K.shape == (2, model.sys.n_v) and E.real.max() < 0


def test_simulate_command_and_bad_K(tmp_path, capsys):
    K = np.zeros((2, 3))
    from descriptorlqr.io import save_feedback

    save_feedback(K, tmp_path / "bad.mtx")
    rc = main(["simulate", "--level", "0", "--re", "100", "--K", str(tmp_path / "bad.mtx"), "--T", "0.1",
               "--out", str(tmp_path)])
    assert rc == 2
    assert "has shape" in capsys.readouterr().err
    rc = main(["simulate", "--level", "0", "--re", "100", "--T", "0.2", "--out", str(tmp_path)])
    assert rc == 0 and (tmp_path / "simulation.npz").exists()
