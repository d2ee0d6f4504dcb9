"""Every example script runs on the coarsest setting (level 0, few parameters)."""

import importlib.util
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_eigenvalues_over_re(tmp_path):
    data = _load("eigenvalues_over_re").main(["--level", "0", "--re", "200", "300", "--k", "6", "--out", str(tmp_path)])
    assert not data["200"]["unstable"] and len(data["300"]["unstable"]) == 2
    assert (tmp_path / "figure2.png").exists()


def test_newton_over_re_and_lambda(tmp_path):
    data = _load("newton_over_re_and_lambda").main(
        ["--level", "0", "--re", "100", "--lams", "0.1", "10", "--out", str(tmp_path)])
    assert data["over_re"]["100"]["kchange"][-1] < 1e-8
    assert (tmp_path / "figure6.png").exists() and (tmp_path / "figure7.png").exists()


@pytest.mark.slow
def test_newton_over_levels(tmp_path):
    data = _load("newton_over_levels").main(["--levels", "0", "1", "--out", str(tmp_path)])
    assert all(d["residuals"][-1] < 1e-10 for d in data.values())


def test_timings_table(tmp_path):
    data = _load("timings_table").main(["--levels", "0", "--re", "100", "--method", "radi", "--out", str(tmp_path)])
    assert data["0,100"]["residual"] < 1e-10
    assert "Re 100" in (tmp_path / "table2.md").read_text()


def test_control_cost(tmp_path):
    data = _load("control_cost").main(["--level", "0", "--re", "100", "--lams", "0.1", "10", "--out", str(tmp_path)])
    assert data["100,10"] > data["100,0.1"] > 0  # more output weight, more control


def test_dfg_benchmark(tmp_path):
    data = _load("dfg_benchmark").main(["--levels", "0", "--periodic-levels", "--critical-levels",
                                        "--out", str(tmp_path)])
    lo, hi = data["reference"]["2D-1"]["pressure_difference"]
    assert lo - 1e-3 < data["2D-1"][0]["pressure_difference"] < hi + 1e-3
    assert (tmp_path / "dfg_2d1.png").exists() and (tmp_path / "dfg.json").exists()


@pytest.mark.slow
def test_dfg_2d2_level1_beside_the_published_intervals(tmp_path):
    """Case 2D-2 on level 1 (about 4 minutes): Strouhal number and Δp inside the published intervals.

    The maxima converge from below (docs/benchmarks.md): level 1 gives max c_D 3.2199 and max c_L
    0.9807, level 2 3.2253 (inside) and 0.9859, so level 1 is asserted within 0.2 % and 1.5 % of the
    intervals' lower ends and below their upper ends.
    """
    data = _load("dfg_benchmark").main(["--levels", "--periodic-levels", "1", "--critical-levels", "--T", "8",
                                        "--scheme", "imex", "--dt", "0.001", "--out", str(tmp_path)])
    ref, row = data["reference"]["2D-2"], data["2D-2"][0]
    assert ref["strouhal"][0] <= row["strouhal"] <= ref["strouhal"][1]
    assert ref["pressure_difference"][0] <= row["pressure_difference"] <= ref["pressure_difference"][1]
    for name, below in (("max_drag_coefficient", 2e-3), ("max_lift_coefficient", 1.5e-2)):
        lo, hi = ref[name]
        assert lo * (1 - below) <= row[name] <= hi, name
    assert row["period_spread"] < 1e-3  # periodic over the periods read


@pytest.mark.slow
def test_nonlinear_questions(tmp_path):
    """The study on the coarse cylinder with one λ and short runs: the table and figure are written."""
    data = _load("nonlinear_questions").main(
        ["--geometry", "cylinder", "--lams", "1", "--T", "1.0", "--T-saturate", "1.0", "--basin", "0.05", "0.05",
         "--out", str(tmp_path)])
    rows = data["cylinder"]["rows"]
    assert set(rows) == {"no feedback", "K0", "K(λ=1)"}
    assert rows["K(λ=1)"]["a"]["decay_rate"] > 0 > rows["no feedback"]["a"]["decay_rate"]
    assert (tmp_path / "table.md").exists() and (tmp_path / "nonlinear_questions.png").exists()
