"""Does the feedback stop the shedding of the nonlinear flow?  K0 and K(λ), switched on early or late.

For each geometry (the paper's ellipse, level 1, Re 300; the DFG cylinder, Re 100) and each
feedback — the Bernoulli ``K0`` and the Riccati ``K(λ)`` for λ ∈ {0.1, 0.5, 1, 2, 5} — two
experiments:

(a) feedback from t = 0, from ``v(0) = w + z0`` (the small perturbation of the demo);
(b) feedback switched on in the fully developed vortex street (the saturated uncontrolled flow).

Each run reports whether the shedding dies (the output at the end below 1 % of its peak after
switch-on), how fast (fitted decay rate of ‖y‖ and the time to 1 %), and the peak control
``max |u|``.  A basin estimate follows: the largest amplitude of the initial perturbation (a
projected Gaussian bump of vertical velocity, in units of the mean inflow) from which each
feedback brings the flow back to ``w`` (:func:`brought_back`), multiplying the amplitude by
``--basin-factor`` until it fails; a basin at the last amplitude tried is a lower bound.

    python examples/nonlinear_questions.py                      # both geometries, the defaults
    python examples/nonlinear_questions.py --geometry cylinder --level 0
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from descriptorlqr import cylinder, von_karman
from descriptorlqr.closed_loop import decay_rate
from descriptorlqr.flows.simulate import SimulationError, initial_perturbation, simulate
from descriptorlqr.plotting import save

#: Per geometry: builder, Reynolds number, default level, simulated times (switch-on runs, basin runs,
#: saturation), step, the perturbation bump (centre, radius) and its amplitudes (small; to saturate).
GEOMETRIES = {
    "ellipse": {"build": von_karman, "Re": 300.0, "level": 1, "T": 40.0, "T_basin": 20.0, "T_saturate": 40.0,
                "dt": 0.02, "scheme": "semi-implicit", "bump": ((1.5, 0.5), 0.1), "amplitude": 1e-2,
                "saturate_amplitude": 0.5},
    "cylinder": {"build": cylinder, "Re": 100.0, "level": 0, "T": 4.0, "T_basin": 3.0, "T_saturate": 8.0,
                 "dt": 0.005, "scheme": "semi-implicit", "bump": ((0.35, 0.2), 0.05), "amplitude": 1e-2,
                 "saturate_amplitude": 0.1},
}
LAMS = (0.1, 0.5, 1.0, 2.0, 5.0)
DIES = 1e-2


def feedbacks(model, lams) -> dict:
    """``K0`` and ``K(λ)`` of a model (each ``K(λ)`` by the default method, RADI on these sizes)."""
    out = {"K0": model.sys.bernoulli().K0}
    for lam in lams:
        t0 = time.perf_counter()
        res = model.sys.lqr(lam=lam)
        out[f"K(λ={lam:g})"] = res.K
        print(f"  K(λ={lam:g}): ‖K‖ {np.linalg.norm(res.K):.3g}, certified residual "
              f"{res.history.certified_residual:.1e}  [{time.perf_counter() - t0:.1f} s]", flush=True)
    return out


def summarise(run, t_on: float) -> dict:
    """Whether and how fast the output dies after ``t_on``, and the peak control."""
    after = run.t >= t_on - 1e-12
    t, ny = run.t[after], np.linalg.norm(run.y[after], axis=1)
    peak = float(ny.max())
    tail = ny[t >= t[0] + 0.9 * (t[-1] - t[0])]
    below = np.flatnonzero(ny > DIES * peak)
    t_1pc = float(t[below[-1] + 1] - t_on) if below.size and below[-1] + 1 < t.size else float("nan")
    shifted = type(run)(t - t_on, run.y[after], run.u[after], run.energy[after])
    return {"dies": bool(tail.max() < DIES * peak), "decay_rate": decay_rate(shifted), "time_to_1pc": t_1pc,
            "u_max": float(np.abs(run.u[after]).max()), "y_end_over_peak": float(tail.max() / peak)}


def run_or_fail(model, K, **kwargs):
    try:
        return simulate(model, K, progress=False, **kwargs)
    except SimulationError as exc:
        print(f"    blew up: {exc}", flush=True)
        return None


def saturated_state(model, g: dict, out: Path) -> np.ndarray:
    """The uncontrolled flow after ``T_saturate`` from a larger bump: the developed vortex street."""
    z0 = initial_perturbation(model, g["saturate_amplitude"], *g["bump"])
    run = simulate(model, None, T=g["T_saturate"], dt=g["dt"], scheme=g["scheme"], z0=z0,
                   snapshot_times=[g["T_saturate"]])
    run.save(out / "saturation.npz")
    ny = np.linalg.norm(run.y, axis=1)
    last = ny[run.t > 0.8 * g["T_saturate"]].max()
    print(f"  saturation: max ‖y‖ over the last 20 % {last:.3g}, over the run {ny.max():.3g}", flush=True)
    v = run.snapshots[g["T_saturate"]]
    return (v - model.w_full)[model.free]


def brought_back(run) -> bool:
    """The run stays finite, ends below its initial ‖v − w‖, and ‖v − w‖ at least halves over its last quarter.

    The last condition tells a flow still decaying to ``w`` (however slowly) from one caught on
    the street's limit cycle, whose ‖v − w‖ oscillates about a constant.
    """
    if run is None:
        return False
    size = np.sqrt(2 * run.energy)
    last_quarter = size[run.t >= 0.75 * run.t[-1]]
    return bool(size[-1] < size[0] and last_quarter[-1] < 0.5 * last_quarter[0])


def basin(model, K, g: dict, start: float, limit: float, factor: float) -> float:
    """Largest bump amplitude (``start`` times powers of ``factor``) brought back to ``w``; 0 if none."""
    best, amplitude = 0.0, start
    while amplitude <= limit * (1 + 1e-9):
        z0 = initial_perturbation(model, amplitude, *g["bump"])
        back = brought_back(run_or_fail(model, K, T=g["T_basin"], dt=g["dt"], scheme=g["scheme"], z0=z0))
        print(f"    amplitude {amplitude:.3g}: {'back' if back else 'not back'}", flush=True)
        if not back:
            break
        best, amplitude = amplitude, factor * amplitude
    return best


def study(name: str, level: int, lams, out: Path, basin_range, factor: float) -> dict:
    g = GEOMETRIES[name]
    t0 = time.perf_counter()
    model = g["build"](level=level, Re=g["Re"])
    print(f"{model.summary()}  [{time.perf_counter() - t0:.1f} s]", flush=True)
    gains = feedbacks(model, lams)
    z_small = initial_perturbation(model, g["amplitude"], *g["bump"])
    z_developed = saturated_state(model, g, out)
    rows, traces = {}, {"a": {}, "b": {}}
    for label, K in {"no feedback": None, **gains}.items():
        row = {}
        for case, z0 in (("a", z_small), ("b", z_developed)):
            run = run_or_fail(model, K, T=g["T"], dt=g["dt"], scheme=g["scheme"], z0=z0)
            row[case] = summarise(run, 0.0) if run is not None else {"dies": False, "blew_up": True}
            if run is not None:
                traces[case][label] = (run.t, np.linalg.norm(run.y, axis=1))
            print(f"  {label} ({case}): {row[case]}", flush=True)
        if K is not None:
            row["basin"] = basin(model, K, g, *basin_range, factor)
            print(f"  {label}: basin amplitude {row['basin']:.3g}", flush=True)
        rows[label] = row
    return {"model": model.summary(), "Re": g["Re"], "level": level, "T": g["T"], "dt": g["dt"],
            "T_saturate": g["T_saturate"], "T_basin": g["T_basin"], "basin_range": list(basin_range),
            "rows": rows, "traces": traces}


def table(name: str, result: dict) -> str:
    lines = [f"### {name}: {result['model']} (runs of T = {result['T']:g}, dt = {result['dt']:g})", "",
             "| feedback | (a) dies | (a) rate | (a) t to 1 % | (a) max \\|u\\| | (b) dies | (b) rate | (b) t to 1 % | "
             "(b) max \\|u\\| | basin amplitude |", "|---|---|---|---|---|---|---|---|---|---|"]
    for label, row in result["rows"].items():
        cells = []
        for case in ("a", "b"):
            r = row[case]
            if r.get("blew_up"):
                cells += ["blew up", "", "", ""]
            else:
                cells += ["yes" if r["dies"] else "no", f"{r['decay_rate']:.3g}", f"{r['time_to_1pc']:.3g}",
                          f"{r['u_max']:.3g}"]
        if "basin" in row:  # the last amplitude tried still brought back: a lower bound
            at_limit = row["basin"] >= result["basin_range"][1] * (1 - 1e-9)
            cells.append(("≥ " if at_limit else "") + f"{row['basin']:.3g}")
        else:
            cells.append("")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def figure(results: dict):
    fig, axes = plt.subplots(len(results), 2, figsize=(12, 3.4 * len(results)), squeeze=False)
    for row, (name, result) in zip(axes, results.items(), strict=True):
        for ax, case, title in zip(row, ("a", "b"), ("(a) from t = 0", "(b) in the developed street"), strict=True):
            for label, (t, ny) in result["traces"][case].items():
                ax.semilogy(t, ny, label=label, lw=1.5 if label == "K0" else 1.0,
                            color="k" if label == "no feedback" else None)
            ax.set_title(f"{name}, Re {result['Re']:g}: {title}", fontsize=10)
            ax.set_xlabel("time after switch-on")
            ax.set_ylabel("‖y‖")
        row[0].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return fig


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--geometry", choices=["both", *GEOMETRIES], default="both")
    ap.add_argument("--level", type=int, default=None, help="refinement level (default: per geometry)")
    ap.add_argument("--lams", type=float, nargs="+", default=list(LAMS))
    ap.add_argument("--T", type=float, default=None, help="simulated time of each run (default: per geometry)")
    ap.add_argument("--T-saturate", type=float, default=None, help="uncontrolled time to the developed street")
    ap.add_argument("--basin", type=float, nargs=2, default=[0.05, 12.8], help="first and last amplitude tried")
    ap.add_argument("--basin-factor", type=float, default=4.0, help="ratio of successive amplitudes tried")
    ap.add_argument("--out", default="out/examples/nonlinear_questions")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    names = list(GEOMETRIES) if args.geometry == "both" else [args.geometry]
    results = {}
    for name in names:
        g = GEOMETRIES[name]
        for key, value in (("T", args.T), ("T_basin", args.T), ("T_saturate", args.T_saturate)):
            if value is not None:
                g[key] = value
        results[name] = study(name, g["level"] if args.level is None else args.level, args.lams, out / name,
                              args.basin, args.basin_factor)
    text = "\n".join(table(name, r) for name, r in results.items())
    (out / "table.md").write_text(text)
    save(figure(results), out / "nonlinear_questions.png")
    plain = {name: {k: v for k, v in r.items() if k != "traces"} for name, r in results.items()}
    (out / "nonlinear_questions.json").write_text(json.dumps(plain, indent=2))
    print(text)
    print(f"wrote {out}/table.md, nonlinear_questions.png, nonlinear_questions.json")
    return plain


if __name__ == "__main__":
    main()
