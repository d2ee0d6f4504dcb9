import re

import meshio
import numpy as np
import pytest

import descriptorlqr
from descriptorlqr import von_karman
from descriptorlqr.cli import main
from descriptorlqr.io import load_result


def test_lqr_command_writes_K(tmp_path, capsys):
    path = tmp_path / "K.npz"
    rc = main(["lqr", "--level", "0", "--re", "500", "--lam", "1", "--method", "radi", "--out", str(tmp_path)])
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


def test_simulate_shows_the_uncontrolled_run_beside_K_and_writes_paraview_files(tmp_path, capsys):
    from descriptorlqr.io import save_feedback

    model = von_karman(level=0, Re=100.0)
    save_feedback(np.zeros((model.sys.ninputs, model.sys.n_v)), tmp_path / "K.mtx")
    rc = main(["simulate", "--level", "0", "--re", "100", "--K", str(tmp_path / "K.mtx"), "--T", "0.1", "--vtk",
               "--vtk-every", "0.05", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "simulating 'K'" in out and "simulating 'no feedback'" in out
    # K = 0: the two runs are the same run, and both are in the figure's data and the ParaView series
    for name in ("flow.xdmf", "flow.h5", "flow_no_feedback.xdmf", "steady.vtu", "simulation.png"):
        assert (tmp_path / name).exists(), name
    with meshio.xdmf.TimeSeriesReader(tmp_path / "flow.xdmf") as a, \
            meshio.xdmf.TimeSeriesReader(tmp_path / "flow_no_feedback.xdmf") as b:
        a.read_points_cells()
        b.read_points_cells()
        assert a.num_steps == b.num_steps == 3  # t = 0, 0.05, 0.1
        assert np.array_equal(a.read_data(2)[1]["velocity"], b.read_data(2)[1]["velocity"])
    assert {"w", "pressure"} <= set(meshio.read(tmp_path / "steady.vtu").point_data)


def test_every_command_writes_under_out_command_by_default(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["eigs", "--level", "0", "--re", "100", "--k", "4"]) == 0
    assert (tmp_path / "out" / "eigs" / "spectrum.png").exists()
    assert main(["lqr", "--level", "0", "--re", "100", "--format", "mtx"]) == 0
    assert (tmp_path / "out" / "lqr" / "K.mtx").exists()
    assert main(["simulate", "--level", "0", "--re", "100", "--T", "0.02"]) == 0
    assert (tmp_path / "out" / "simulate" / "simulation.npz").exists()
    assert "wrote out/simulate/simulation.npz, out/simulate/simulation.png" in capsys.readouterr().out


def test_version_and_help_with_examples(capsys):
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.strip() == f"descriptorlqr {descriptorlqr.__version__}"
    for command in ("demo", "lqr", "simulate", "eigs"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = capsys.readouterr().out
        assert "examples:" in text and f"descriptorlqr {command}" in text and f"default out/{command}" in text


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


def test_model_option_fills_the_defaults_of_each_flow():
    from descriptorlqr.cli import _model_defaults, build_parser

    parser = build_parser()
    for argv, expected in ((["demo"], (1, 300.0, 2.0, 60.0)), (["demo", "--model", "cylinder"], (0, 100.0, 1.0, 8.0)),
                           (["demo", "--model", "cylinder", "--re", "80", "--T", "3"], (0, 80.0, 1.0, 3.0))):
        args = parser.parse_args(argv)
        _model_defaults(args)
        assert (args.level, args.re, args.lam, args.T) == expected, argv
        assert args.scheme == "semi-implicit"
    args = parser.parse_args(["simulate", "--model", "cylinder"])
    _model_defaults(args)
    assert (args.level, args.re, args.T) == (0, 100.0, 5.0)
    with pytest.raises(SystemExit):
        parser.parse_args(["eigs", "--model", "cavity"])


@pytest.mark.slow
def test_eigs_of_the_cylinder(tmp_path, capsys):
    assert main(["eigs", "--model", "cylinder", "--k", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "DFG cylinder level 0, Re=100" in out and (tmp_path / "spectrum.png").exists()
    assert re.search(r"\+2\.45\d+ \+17\.2\d+j", out)  # the unstable shedding pair
