import re

import numpy as np

from descriptorlqr import von_karman
from descriptorlqr.cli import main
from descriptorlqr.io import load_result


def test_lqr_command_writes_K(tmp_path, capsys):
    path = tmp_path / "K.npz"
    rc = main(["lqr", "--level", "0", "--re", "500", "--lam", "1", "--method", "radi", "-o", str(path)])
    out = capsys.readouterr().out
    assert rc == 0
    summary = re.search(r"K0: (\w+); certified relative residual ([0-9.e+-]+); "
                        r"max Re\(closed-loop eigenvalue\) ([0-9.e+-]+)", out)
    assert summary, out
    assert summary.group(1) == "bernoulli" and float(summary.group(2)) <= 1e-10 and float(summary.group(3)) < 0
    saved = load_result(path)
    K = saved.K
    assert saved.metadata["level"] == 0 and saved.metadata["Re"] == 500.0 and saved.metadata["weights"]["lam"] == 1.0
    assert saved.history.certified_residual == float(summary.group(2)) or \
        f"{saved.history.certified_residual:.3e}" == summary.group(2)
    model = von_karman(level=0, Re=500.0)
    E = model.sys.eigs(k=6, sigma=0.5 + 3j, K=K)  # the written K stabilises: the shedding modes moved left
    assert K.shape == (2, model.sys.n_v) and E.real.max() < 0
    # a run at another Reynolds number says so
    rc = main(["simulate", "--level", "0", "--re", "300", "--K", str(path), "--T", "0.05", "--out", str(tmp_path)])
    assert rc == 0
    assert "was computed for Re 500, this run has Re 300" in capsys.readouterr().err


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
