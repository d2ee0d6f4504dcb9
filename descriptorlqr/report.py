"""``descriptorlqr demo``: model, spectrum, K0, K, three closed-loop runs and a Markdown report."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

__all__ = ["run_demo"]


def _fmt(z: complex) -> str:
    return f"{z.real:+.4f} {z.imag:+.4f}j"


def run_demo(args) -> int:
    """Run the main job (see ``descriptorlqr demo --help``) and write ``<out>/report.md``."""
    from .closed_loop import decay_rate, run_closed_loop_experiment, shedding_frequency
    from .flows.catalog import MODELS, build
    from .flows.schemes import run_step
    from .plotting import animate, plot_outputs, plot_snapshots, save

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    times = {}
    t0 = time.perf_counter()
    model = build(args.model, level=args.level, Re=args.re, backend=args.backend)
    times["model"] = time.perf_counter() - t0
    args.dt = run_step(args.scheme, args.T, model.setup.time_scale, args.dt)
    defaults = MODELS[args.model]
    s = model.sizes()
    print(f"{model.summary()}  [{times['model']:.1f} s]", flush=True)

    unstable, K0, res = _spectrum_and_feedback(model, args, out, times)
    hist = res.history

    frames = np.arange(0.0, min(args.T, 120 * defaults.frame) + 1e-9, defaults.frame)
    gif_times = [float(t) for t in frames] if not args.no_gif else []
    t_snap = min(defaults.snapshot, args.T)  # Figure 13 shows t = 25
    snap_times = sorted({t_snap, *gif_times})
    t0 = time.perf_counter()
    runs = run_closed_loop_experiment(model, {"no feedback": None, "K0": K0, "K": res.K}, T=args.T, dt=args.dt,
                                      amplitude=args.amplitude, snapshot_times=snap_times, out_dir=out,
                                      scheme=args.scheme)
    times["simulations"] = time.perf_counter() - t0
    save(plot_outputs(runs, title=f"Nonlinear closed loop, level {args.level}, Re={args.re:g}, λ={args.lam:g}"),
         out / "outputs.png")
    save(plot_snapshots(model, runs, t_snap), out / "snapshots.png")
    if not args.no_gif:
        animate(model, runs["K"], out / "controlled.gif")
    paraview = _paraview_files(model, runs, t_snap, out / "paraview")

    lqg_numbers = _output_feedback(model, res, K0, args, out, runs) if args.output_feedback else None
    omega = shedding_frequency(runs["no feedback"])
    im_unstable = float(np.max(np.abs(unstable.imag))) if unstable.size else float("nan")
    numbers = {
        "model": model.name, "level": args.level, "Re": args.re, "lam": args.lam, "snapshot_time": t_snap,
        "n_v": s["n_v"], "n_p": s["n_p"],
        "paper_n_v": s["paper_n_v"], "paper_n_p": s["paper_n_p"],
        "unstable_eigenvalues": [[z.real, z.imag] for z in unstable],
        "newton_steps": len(hist.steps), "adi_steps": [st["adi_steps"] for st in hist.steps],
        "final_residual": hist.final_residual, "certified_residual": hist.certified_residual,
        "K_norm": float(np.linalg.norm(res.K)),
        "K0_norm": float(np.linalg.norm(K0)), "closed_loop_max_real_K": float(res.E.real.max()),
        "shedding_omega": omega, "unstable_imag": im_unstable,
        "runs": {k: {**r.decay(), "decay_rate": decay_rate(r), "u_max": float(np.abs(r.u).max()),
                     "y_peak": float(np.linalg.norm(r.y, axis=1).max())} for k, r in runs.items()},
        "seconds": times, "solver": hist.solver, "output_feedback": lqg_numbers,
        "paraview_files": [str(f.relative_to(out)) for f in paraview],
    }
    (out / "numbers.json").write_text(json.dumps(numbers, indent=2))
    (out / "report.md").write_text(_report(numbers, args, hist) + (_lqg_report(lqg_numbers) if lqg_numbers else ""))
    print(f"shedding angular frequency {omega:.3f} vs Im λ = {im_unstable:.3f} "
          f"({100 * abs(omega - im_unstable) / im_unstable:.1f} % apart)")
    for k, r in numbers["runs"].items():
        print(f"  {k:12s}: final/peak ‖y‖ = {r['y_final_over_peak']:.2e}, final/peak ‖v−w‖ = "
              f"{r['state_final_over_peak']:.2e}, decay rate {r['decay_rate']:.3f}")
    print(f"wrote {out / 'report.md'} (figures and data beside it)")
    return 0


def _spectrum_and_feedback(model, args, out: Path, times: dict):
    """The unstable open-loop eigenvalues, ``K0`` and ``K``'s result (Newton–ADI from ``K0``); figures and files."""
    from .io import save_feedback
    from .plotting import plot_newton, plot_spectrum, save

    t0 = time.perf_counter()
    lam_ol = model.sys.eigs(k=args.k, sigma=model.eig_shift)
    lam_ol = np.concatenate([lam_ol, lam_ol.conj()[lam_ol.imag != 0]])
    unstable = lam_ol[lam_ol.real > 0]
    times["spectrum"] = time.perf_counter() - t0
    print("unstable finite eigenvalues: " + (", ".join(_fmt(z) for z in unstable if z.imag >= 0) or "none"), flush=True)

    t0 = time.perf_counter()
    bern = model.sys.bernoulli()
    K0 = bern.K0
    times["K0"] = time.perf_counter() - t0
    print(f"K0 from the Bernoulli equation: ‖K0‖ = {np.linalg.norm(K0):.4g}  [{times['K0']:.1f} s]", flush=True)

    print(f"Newton–ADI, λ = {args.lam:g}:", flush=True)
    t0 = time.perf_counter()
    res = model.sys.lqr(lam=args.lam, K0=K0 if bern.eigenvalues.size else None, method="newton-adi")
    times["K"] = time.perf_counter() - t0
    hist = res.history
    print(hist.table(), flush=True)
    lam_k0 = model.sys.eigs(k=args.k, sigma=model.eig_shift, K=K0)
    lam_k = res.E
    save(plot_spectrum({"open loop": lam_ol, "K0": np.concatenate([lam_k0, lam_k0.conj()]), "K": lam_k},
                       title=f"Finite eigenvalues, level {args.level}, Re={args.re:g}"), out / "spectrum.png")
    save(plot_newton({f"Re={args.re:g}, λ={args.lam:g}": hist},
                     title=f"Newton–ADI, level {args.level}, Re={args.re:g}, λ={args.lam:g}"), out / "newton.png")
    save_feedback(res.K, out / "K.mtx")
    save_feedback(K0, out / "K0.mtx")

    return unstable, K0, res


def _paraview_files(model, runs: dict, t_snap: float, folder: Path) -> list[Path]:
    """The steady state, the rightmost eigenvectors, the Figure-13 fields of every run, the controlled run."""
    from .flows.export import write_fields, write_model, write_time_series

    files = write_model(folder, model)
    snapshots = {label.replace(" ", "_"): r.snapshots[t_snap] for label, r in runs.items() if t_snap in r.snapshots}
    files.append(write_fields(folder / f"snapshots_t{t_snap:g}.vtu", model, snapshots))
    if len(runs["K"].snapshots) > 1:
        files.append(write_time_series(folder / "controlled.xdmf", model, runs["K"]))
    return files


def _output_feedback(model, res, K0, args, out, runs) -> dict:
    """LQG from the probes: the design, reduced orders, the table of runs and linear loops, robustness; figures."""
    from functools import partial

    from .closed_loop import decay_rate
    from .errors import StabilityError
    from .flows.catalog import build
    from .output_feedback import design_lqg, linear_eigenvalues, loop_runs, nearby_plants
    from .plotting import plot_characteristic_values, plot_outputs, plot_spectrum, save

    t0 = time.perf_counter()
    full, reduced = design_lqg(model, res, rv=LQG_RV, noise=args.noise, error_bounds=args.error_bounds,
                               orders=[args.order] if args.order else [])
    t_design = time.perf_counter() - t0
    accepted = {r: c for r, c in reduced.items() if not isinstance(c, StabilityError)}
    tried = {r: c.result if isinstance(c, StabilityError) else c for r, c in reduced.items()}  # refused ones too
    orders = {r: {"error_bound": float(c.error_bound), "stable": r in accepted,
                  "rightmost": _pair(c.loop.eigenvalues[0])} for r, c in tried.items()}
    print(f"  LQG: observer and reduction in {t_design:.1f} s; full order {full.order}, reduced orders "
          + ", ".join(f"{r} ({'stable' if v['stable'] else 'refused'})" for r, v in orders.items()), flush=True)

    # the design plant: the state-feedback runs of the demo, then the compensators'
    rows = []
    for label, controller in (("no feedback", None), ("K0", K0), ("K", res.K)):
        r = runs[label]
        ny = np.linalg.norm(r.y, axis=1)
        rows.append({"controller": label, "rightmost": _pair(linear_eigenvalues(model, controller)[0]),
                     "y_peak": float(ny.max()), "y_final_over_peak": float(r.decay()["y_final_over_peak"]),
                     "decay_rate": decay_rate(r)})
    controllers = {f"LQG full order ({full.order})": full,
                   **{f"LQG reduced, order {r}": c for r, c in accepted.items()}}
    design = loop_runs({"design": model}, controllers, T=args.T, dt=args.dt, amplitude=args.amplitude,
                       scheme=args.scheme)
    rows += [{**d.as_dict(), "controller": d.controller, "rightmost": _pair(d.rightmost)} for d in design]
    save(plot_outputs({"state feedback K": runs["K"], **{d.controller: d.result for d in design if d.result}},
                      title=f"State feedback vs LQG from the probes, level {args.level}, Re={args.re:g}, "
                            f"λ={args.lam:g} (noise {args.noise:g})"), out / "output_feedback.png")
    save(plot_spectrum({"A − BK": res.E, "A − LC": full.estimator.E,
                        **{f"loop, {d.controller}": d.eigenvalues for d in design if d.eigenvalues is not None}},
                       title="Linear loops with the compensators (finite eigenvalues found)"), out / "lqg_spectra.png")
    save(plot_characteristic_values(full.balancing, {r: v["stable"] for r, v in orders.items()},
                                    title=f"LQG characteristic values, level {args.level}, Re={args.re:g}"),
         out / "characteristic_values.png")

    robustness = []
    if not args.no_robustness:
        plants = nearby_plants(partial(build, args.model, backend=args.backend), args.level, args.re)
        smallest = min(accepted) if accepted else None
        on_nearby = {"K": res.K, f"LQG full order ({full.order})": full,
                     **({f"LQG reduced, order {smallest}": accepted[smallest]} if smallest else {})}
        print("  robustness: the design's controllers on nearby plants", flush=True)
        robust = loop_runs(plants, on_nearby, T=args.T, dt=args.dt, amplitude=args.amplitude, scheme=args.scheme)
        robustness = [{**d.as_dict(), "rightmost": _pair(d.rightmost)} for d in robust]
        save(plot_outputs({f"{d.plant}: {d.controller}": d.result for d in robust if d.result is not None},
                          title=f"The controllers of level {args.level}, Re={args.re:g} on nearby plants"),
             out / "robustness.png")
    return {"observer_rv": LQG_RV, "design_seconds": t_design, "full_order": full.order, "orders": orders,
            "error_bounds": list(args.error_bounds), "margin": full.balancing.stability_margin,
            "lqg_characteristic_values": full.balancing.values[:60].tolist(), "rows": rows,
            "robustness": robustness, "noise": args.noise, "probes": model.probes.shape[0],
            "observer_rightmost": _pair(full.estimator.E[0])}


#: Measurement-noise intensity of the demo's observer (``lqe(rv=...)``): the observer gain is
#: about ``1/rv`` times that of ``rv = 1``; measured in ``docs/benchmarks.md``, "LQG on the cylinder".
LQG_RV = 1e-2


def _pair(z) -> list:
    """A complex number as ``[re, im]`` (JSON)."""
    z = complex(z)
    return [z.real, z.imag]


def _z(pair) -> str:
    return "—" if not np.isfinite(pair[0]) else f"{pair[0]:+.4f} {pair[1]:+.4f}j"


def _lqg_report(n: dict) -> str:
    rows = "\n".join(f"| {r['controller']} | {r['y_peak']:.3e} | {r['y_final_over_peak']:.2e} | "
                     f"{r['decay_rate']:.3f} | {_z(r['rightmost'])} |" for r in n["rows"])
    orders = "\n".join(f"| {r} | {v['error_bound']:.2e} | {_z(v['rightmost'])} | "
                       f"{'stable' if v['stable'] else 'refused: unstable loop'} |" for r, v in n["orders"].items())
    robust = "\n".join(f"| {r['plant']} | {r['controller']} | {_z(r['rightmost'])} | {r['y_final_over_peak']:.2e} | "
                       f"{r['decay_rate']:.3f} | {r['note']} |" for r in n["robustness"])
    robust_section = f"""
### Robustness: the design's controllers on nearby plants

| plant | controller | linear loop's rightmost eigenvalue | final/peak ‖y‖ | decay rate | note |
|---|---|---|---|---|---|
{robust}

![robustness](robustness.png)
""" if n["robustness"] else ""
    return f"""
## Output feedback (LQG from the {n['probes']} probes, measurement noise {n['noise']:g})

Observer: `lqe(rv={n['observer_rv']:g})`, rightmost eigenvalue of A − LC {_z(n['observer_rightmost'])};
full order {n['full_order']}. The linear loop of plant and compensator is searched like `lqr`'s closed-loop
check; for the full-order compensator on its own plant its eigenvalues are those of A − BK and A − LC.

| run | peak ‖y‖ | final/peak ‖y‖ | decay rate of ‖y‖ | linear loop's rightmost eigenvalue |
|---|---|---|---|---|
{rows}

![output feedback](output_feedback.png)

### Reduced compensators (LQG balanced truncation)

Orders from the error bounds {', '.join(f'{b:g}' for b in n['error_bounds'])} (ε_r = 2 Σ_{{k>r}} γ_k/√(1+γ_k²));
a reduced compensator whose loop with the full plant has an unstable eigenvalue is refused. The margin
(1 + γ₁²)^(-1/2) = {n['margin']:.3e} guarantees a stable loop for ε_r below it only for normalised weights
(λ = 1, rv = 1), which this design does not use.

| order | error bound ε_r | loop's rightmost eigenvalue | |
|---|---|---|---|
{orders}

![characteristic values](characteristic_values.png) ![loop spectra](lqg_spectra.png)
{robust_section}"""


def _report(n: dict, args, hist) -> str:
    runs = n["runs"]
    rows = "\n".join(
        f"| {k} | {r['y_peak']:.3e} | {r['y_final_over_peak']:.2e} | {r['state_final_over_peak']:.2e} | "
        f"{r['decay_rate']:.3f} | {r['u_max']:.3e} |" for k, r in runs.items())
    unstable = ", ".join(f"{a:+.4f} {b:+.4f}j" for a, b in n["unstable_eigenvalues"]) or "none"
    secs = ", ".join(f"{k} {v:.1f} s" for k, v in n["seconds"].items())
    paper = f" (paper Table 1: {n['paper_n_v']} / {n['paper_n_p']})" if n["paper_n_v"] else ""
    return f"""# descriptorlqr demo: {n['model']}, level {n['level']}, Re = {n['Re']:g}, λ = {n['lam']:g}

| quantity | value |
|---|---|
| free velocity / pressure unknowns | {n['n_v']} / {n['n_p']}{paper} |
| unstable finite eigenvalues | {unstable} |
| Newton steps (Newton–ADI) | {n['newton_steps']} |
| ADI steps per Newton step | {n['adi_steps']} |
| final relative Riccati residual (iteration) | {n['final_residual']:.2e} |
| certified residual (recomputed from the factor) | {n['certified_residual']:.2e} |
| ‖K0‖_F, ‖K‖_F | {n['K0_norm']:.4g}, {n['K_norm']:.4g} |
| max Re of computed closed-loop eigenvalues (K) | {n['closed_loop_max_real_K']:.4f} |
| shedding angular frequency (uncontrolled run) vs Im λ | {n['shedding_omega']:.3f} vs {n['unstable_imag']:.3f} |
| times | {secs} |

## Newton–ADI convergence

```
{hist.table()}
```

![Newton convergence](newton.png)

![spectrum](spectrum.png)

## Nonlinear closed loop (T = {args.T:g}, dt = {args.dt:g} {args.scheme}, initial perturbation {args.amplitude:g})

| run | peak ‖y‖ | final/peak ‖y‖ | final/peak ‖v − w‖ | decay rate of ‖y‖ | max \\|u\\| |
|---|---|---|---|---|---|
{rows}

![outputs and controls](outputs.png)

Vertical velocity at t = {n['snapshot_time']:g} (red: downward, yellow: zero, white: upward; Figure 13 convention):

![snapshots](snapshots.png)

Animation of the controlled run: `controlled.gif`.

ParaView files (open the `.vtu`, or the `.xdmf` as a time series): {", ".join(f"`{f}`" for f in n["paraview_files"])}
— the steady velocity and pressure, the rightmost eigenvectors (real and imaginary parts), the fields
of this figure for every run, and the controlled run over time.
"""
