import numpy as np

from descriptorlqr.cli import main
from descriptorlqr.io import load_feedback


def test_lqr_command_writes_K(tmp_path, capsys):
    path = tmp_path / "K.mtx"
    rc = main(["lqr", "--level", "0", "--re", "500", "--lam", "1", "--method", "radi", "-o", str(path)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "certified relative residual" in out and "K0: bernoulli" in out
    assert load_feedback(path).shape[0] == 2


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
