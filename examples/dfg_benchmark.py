"""The DFG cylinder benchmark (Schäfer & Turek 1996) on the refinement levels of ``descriptorlqr.cylinder``.

Case 2D-1 (Re 20, steady): drag and lift coefficients and the pressure difference over levels,
beside the published intervals; case 2D-2 (Re 100, periodic): the Strouhal number, the maximal
drag and lift coefficients and Δp half a period after the lift's maximum, from the nonlinear
simulation of the uncontrolled flow; and the critical Reynolds number of the steady flow per level.

    python examples/dfg_benchmark.py --levels 0 1 2 3 4 --periodic-levels 1 2 --critical-levels 0 1
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from descriptorlqr import cylinder
from descriptorlqr.flows.cylinder import DFG_REFERENCE
from descriptorlqr.flows.simulate import initial_perturbation, simulate
from descriptorlqr.flows.stability import critical_reynolds
from descriptorlqr.plotting import save

QUANTITIES = (("drag_coefficient", "drag coefficient $c_D$"), ("lift_coefficient", "lift coefficient $c_L$"),
              ("pressure_difference", r"$\Delta p$"))


def steady_case(levels) -> list[dict]:
    """Case 2D-1 on each level."""
    rows = []
    for level in levels:
        t0 = time.perf_counter()
        model = cylinder(level=level, Re=20.0)
        cd, cl = model.forces()
        rows.append({"level": level, "n_v": model.sys.n_v, "n_p": model.sys.n_p, "drag_coefficient": cd,
                     "lift_coefficient": cl, "pressure_difference": model.pressure_difference(),
                     "seconds": time.perf_counter() - t0})
        print("2D-1 level {level}: n_v {n_v}, cD {drag_coefficient:.5f}, cL {lift_coefficient:.6f}, "
              "Δp {pressure_difference:.5f}  [{seconds:.1f} s]".format(**rows[-1]), flush=True)
    return rows


def periodic_case(level: int, T: float, dt: float | None, scheme: str, periods: int = 6) -> tuple[dict, object]:
    """Case 2D-2 on a level: the uncontrolled flow from a small bump until ``T``, read over its last periods."""
    t0 = time.perf_counter()
    model = cylinder(level=level, Re=100.0)
    # forces every step: sampled at the default 0.0125 s, the maximal lift (period 0.33 s) would be
    # read up to 0.7 % low, near the width of the published interval
    run = simulate(model, None, T=T, dt=dt, z0=initial_perturbation(model, 1e-2), observe=model.force_observer(),
                   progress=False, scheme=scheme, record_every=1)
    t, (cd, cl, dp) = run.t, run.observed.T
    mean = cl[t >= t[-1] / 2].mean()  # of the developed oscillation, not the transient
    up = np.flatnonzero((cl[:-1] - mean < 0) & (cl[1:] - mean >= 0))  # upward crossings of the mean
    crossings = t[up] - (cl[up] - mean) * (t[up + 1] - t[up]) / (cl[up + 1] - cl[up])
    crossings = crossings[-(periods + 1):]
    period = float(np.mean(np.diff(crossings)))
    last = t >= crossings[0]
    k = np.flatnonzero(last)[np.argmax(cl[last])]
    dp_half = float(np.interp(t[k] + period / 2, t, dp))
    row = {"level": level, "n_v": model.sys.n_v, "dt": run.meta["dt"], "scheme": scheme, "T": T,
           "strouhal": 0.1 / period,
           "max_drag_coefficient": float(cd[last].max()), "max_lift_coefficient": float(cl[last].max()),
           "pressure_difference": dp_half, "periods_used": len(crossings) - 1,
           "period_spread": float(np.ptp(np.diff(crossings)) / period), "seconds": time.perf_counter() - t0}
    print("2D-2 level {level}: n_v {n_v}, St {strouhal:.4f}, max cD {max_drag_coefficient:.4f}, max cL "
          "{max_lift_coefficient:.4f}, Δp {pressure_difference:.4f} ({periods_used} periods, spread "
          "{period_spread:.1e})  [{seconds:.1f} s]".format(**row), flush=True)
    return row, run


def plot_periodic(runs: dict):
    """Drag and lift coefficients over time per level."""
    fig, axes = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    for level, run in runs.items():
        axes[0].plot(run.t, run.observed[:, 0], lw=0.8, label=f"level {level}")
        axes[1].plot(run.t, run.observed[:, 1], lw=0.8, label=f"level {level}")
    for ax, key, label in ((axes[0], "max_drag_coefficient", "$c_D$"), (axes[1], "max_lift_coefficient", "$c_L$")):
        ax.axhspan(*DFG_REFERENCE["2D-2"][key], color="tab:green", alpha=0.3, label="published max")
        ax.set_ylabel(label)
    axes[1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8)
    fig.suptitle("DFG benchmark 2D-2 (Re 100): the uncontrolled flow from the steady state plus a small bump")
    return fig


def plot_steady(rows: list[dict]):
    """The three quantities over the unknowns, with the published interval shaded."""
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2))
    n = [r["n_v"] + r["n_p"] for r in rows]
    for ax, (key, label) in zip(axes, QUANTITIES, strict=True):
        lo, hi = DFG_REFERENCE["2D-1"][key]
        ax.axhspan(lo, hi, color="tab:green", alpha=0.25, label="published interval")
        ax.semilogx(n, [r[key] for r in rows], "o-", label="descriptorlqr.cylinder")
        for r, x in zip(rows, n, strict=True):
            ax.annotate(str(r["level"]), (x, r[key]), textcoords="offset points", xytext=(3, 3), fontsize=8)
        ax.set_xlabel("unknowns (velocity + pressure)")
        ax.set_title(label)
    axes[0].legend(fontsize=8)
    fig.suptitle("DFG benchmark 2D-1 (Re 20) over the levels (labels: level)")
    return fig


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--levels", type=int, nargs="*", default=[0, 1, 2, 3, 4], help="levels of case 2D-1")
    ap.add_argument("--periodic-levels", type=int, nargs="*", default=[1, 2], help="levels of case 2D-2")
    ap.add_argument("--T", type=float, default=12.0, help="simulated seconds of case 2D-2")
    ap.add_argument("--dt", type=float, default=None, help="time step of case 2D-2 (default simulate's)")
    ap.add_argument("--scheme", default="semi-implicit", choices=["semi-implicit", "imex"],
                    help="time stepping of case 2D-2")
    ap.add_argument("--critical-levels", type=int, nargs="*", default=[0, 1],
                    help="levels of the critical Reynolds number")
    ap.add_argument("--bracket", type=float, nargs=2, default=[40.0, 60.0], help="Re stable and unstable")
    ap.add_argument("--out", default="out/examples/dfg")
    args = ap.parse_args(argv)
    out = Path(args.out)
    data = {"reference": DFG_REFERENCE, "2D-1": steady_case(args.levels), "critical": []}
    if data["2D-1"]:
        save(plot_steady(data["2D-1"]), out / "dfg_2d1.png")
    data["2D-2"], runs = [], {}
    for level in args.periodic_levels:
        row, runs[level] = periodic_case(level, args.T, args.dt, args.scheme)
        data["2D-2"].append(row)
    if runs:
        save(plot_periodic(runs), out / "dfg_2d2.png")
    for level in args.critical_levels:
        t0 = time.perf_counter()
        crit = critical_reynolds(lambda Re, level=level: cylinder(level=level, Re=Re), tuple(args.bracket), rtol=1e-3)
        data["critical"].append({"level": level, "Re": crit.Re, "omega": crit.eigenvalue.imag,
                                 "strouhal": crit.eigenvalue.imag / (2 * np.pi) * 0.1 / (crit.Re / 100),
                                 "models": len(crit.evaluations), "seconds": time.perf_counter() - t0})
        print("critical Re level {level}: {Re:.2f}, Hopf frequency {omega:.3f} rad/s (Strouhal {strouhal:.4f}), "
              "{models} models  [{seconds:.1f} s]".format(**data["critical"][-1]), flush=True)
    (out / "dfg.json").write_text(json.dumps(data, indent=2))
    print(f"wrote {out}/dfg.json" + (f" and {out}/dfg_2d1.png" if data["2D-1"] else ""))
    return data


if __name__ == "__main__":
    main()
