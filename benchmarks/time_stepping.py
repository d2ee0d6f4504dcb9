"""Time stepping of the nonlinear flow: the semi-implicit BDF2 scheme against the IMEX one (issue 17 item 5).

    python benchmarks/time_stepping.py develop --level 1      # developed shedding, cached
    python benchmarks/time_stepping.py order --level 1        # (1) order of accuracy
    python benchmarks/time_stepping.py largest --level 1      # (2) largest accurate dt
    python benchmarks/time_stepping.py demo --level 1         # (3) the demo's closed-loop runs

All runs at Re 300, uncontrolled unless stated.  ``develop`` runs the flow from a strong
:func:`initial_perturbation` (amplitude 0.5) until the shedding has saturated and keeps the state
(``out/benchmarks/time_stepping_developed_L<level>.npz``); ``order`` and ``largest`` start from it.
Results: ``out/benchmarks/time_stepping_<what>_L<level>.json``.  Single-threaded BLAS/PARDISO
(``OMP_NUM_THREADS=1``, set below) so that the times do not depend on what else runs on the machine.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

OUT = Path("out/benchmarks")
RE = 300.0


def _model(level: int):
    import descriptorlqr as dl

    t0 = time.perf_counter()
    model = dl.von_karman(level=level, Re=RE)
    print(f"{model.summary()} [{time.perf_counter() - t0:.1f} s]", flush=True)
    return model


def _run(model, scheme: str, dt: float, T: float, z0, K=None):
    """One run; ``None`` if it blew up.  Records every step's output (``record_every`` spacing 0.05 at most)."""
    from descriptorlqr.flows.simulate import SimulationError, simulate

    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # the IMEX runs beyond its convective limit
            res = simulate(model, K, T=T, dt=dt, z0=z0, scheme=scheme, record_every=max(1, round(0.05 / dt)),
                           snapshot_times=[T], progress=False)
    except SimulationError as exc:
        print(f"  {scheme:13s} dt {dt:<7g} blew up: {exc}", flush=True)
        return None, time.perf_counter() - t0
    return res, time.perf_counter() - t0


def _final_state(model, res):
    v = res.snapshots[max(res.snapshots)]
    return (v - model.w_full)[model.free]


def _counts(res) -> dict:
    return {k: res.meta[k] for k in ("gmres_iterations", "gmres_max_iterations", "refactorisations", "exact_steps")
            if k in res.meta}


def developed(level: int, model=None, T: float = 40.0):
    """The cached developed state ``z`` (free DOFs) of the level, made on first use (``T`` from amplitude 0.5)."""
    from descriptorlqr.flows.simulate import initial_perturbation

    path = OUT / f"time_stepping_developed_L{level}.npz"
    if path.exists():
        return np.load(path)["z"]
    model = model or _model(level)
    dt = 0.04
    res, sec = _run(model, "semi-implicit", dt, T, initial_perturbation(model, 0.5))
    z = _final_state(model, res)
    ny = np.linalg.norm(res.y, axis=1)
    print(f"developed level {level}: T = {T:g}, dt {dt:g}, {sec:.1f} s, ‖y‖ over the last 10: "
          f"{ny[res.t > T - 10].min():.3f}-{ny[res.t > T - 10].max():.3f}, {_counts(res)}", flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, z=z, T=T, dt=dt)
    return z


def _shedding(res, window: float) -> dict:
    """Amplitude (RMS of ``y − mean`` over all probes) and angular frequency over the last ``window`` of a run."""
    from descriptorlqr.closed_loop import shedding_frequency

    sel = res.t >= res.t[-1] - window
    y = res.y[sel] - res.y[sel].mean(axis=0)
    return {"amplitude": float(np.sqrt(np.mean(np.sum(y**2, axis=1)))),
            "omega": shedding_frequency(res, window=window / res.t[-1])}


def largest(level: int, T: float = 12.0, window: float = 6.0, ref_dt: float = 0.005,
            dts: dict | None = None, tol: float = 0.05, develop_T: float = 40.0) -> dict:
    """(2) Largest dt whose run from the developed state stays finite with the shedding amplitude within ``tol``."""
    model = _model(level)
    z = developed(level, model, develop_T)
    dts = dts or {"imex": [0.005, 0.01, 0.02, 0.04, 0.08], "semi-implicit": [0.01, 0.02, 0.04, 0.08, 0.16]}
    ref, ref_sec = _run(model, "semi-implicit", ref_dt, T, z)
    r0 = _shedding(ref, window)
    print(f"reference semi-implicit dt {ref_dt:g}: amplitude {r0['amplitude']:.4f}, omega {r0['omega']:.4f}, "
          f"{ref_sec:.1f} s {_counts(ref)}", flush=True)
    rows = []
    for scheme, steps in dts.items():
        for dt in steps:
            res, sec = _run(model, scheme, dt, T, z)
            row = {"scheme": scheme, "dt": dt, "seconds": sec, "finite": res is not None}
            if res is not None:
                sh = _shedding(res, window)
                row.update(sh, amplitude_error=sh["amplitude"] / r0["amplitude"] - 1,
                           omega_error=sh["omega"] / r0["omega"] - 1,
                           y_error=float(np.linalg.norm(res.y[-1] - ref.y[-1]) / np.linalg.norm(ref.y[-1])),
                           **_counts(res))
                row["accurate"] = bool(abs(row["amplitude_error"]) <= tol)
                print(f"  {scheme:13s} dt {dt:<6g} amplitude {sh['amplitude']:.4f} "
                      f"({100 * row['amplitude_error']:+.1f} %),"
                      f" omega {sh['omega']:.4f} ({100 * row['omega_error']:+.2f} %), {sec:.1f} s {_counts(res)}",
                      flush=True)
            rows.append(row)
    best = {s: max([r["dt"] for r in rows if r["scheme"] == s and r.get("accurate")], default=None) for s in dts}
    from descriptorlqr.flows.simulate import convective_step_limit

    out = {"level": level, "Re": RE, "n_v": model.sys.n_v, "n_p": model.sys.n_p, "T": T, "window": window,
           "criterion": f"finite and shedding amplitude (RMS of y - mean over the last {window:g}) within "
                        f"{100 * tol:g} % of the reference",
           "reference": {"scheme": "semi-implicit", "dt": ref_dt, **r0, "seconds": ref_sec, **_counts(ref)},
           "imex_convective_step_limit": convective_step_limit(model), "runs": rows, "largest_accurate_dt": best,
           "machine": machine()}
    _write(f"time_stepping_largest_L{level}.json", out)
    print(f"largest accurate dt: {best}", flush=True)
    return out


def order(level: int, T: float = 2.0, amplitude: float = 0.3, ref_dt: float = 0.0025,
          dts=(0.04, 0.02, 0.01, 0.005)) -> dict:
    """(1) Error of y(T) and of the state at T against a small-dt reference, from a strong initial perturbation."""
    from descriptorlqr.flows.simulate import initial_perturbation

    model = _model(level)
    z0 = initial_perturbation(model, amplitude)
    ref, sec = _run(model, "semi-implicit", ref_dt, T, z0)
    zref = _final_state(model, ref)
    M = model.sys.M

    def mnorm(x):
        return float(np.sqrt(x @ (M @ x)))

    print(f"reference semi-implicit dt {ref_dt:g}: ‖y(T)‖ {np.linalg.norm(ref.y[-1]):.4f}, {sec:.1f} s", flush=True)
    rows = []
    for scheme in ("imex", "semi-implicit"):
        prev = None
        for dt in dts:
            res, sec = _run(model, scheme, dt, T, z0)
            row = {"scheme": scheme, "dt": dt, "seconds": sec, "finite": res is not None}
            if res is not None:
                row["y_error"] = float(np.linalg.norm(res.y[-1] - ref.y[-1]) / np.linalg.norm(ref.y[-1]))
                row["state_error"] = mnorm(_final_state(model, res) - zref) / mnorm(zref)
                row.update(_counts(res))
                if prev is not None and prev.get("y_error"):
                    row["order_y"] = float(np.log2(prev["y_error"] / row["y_error"]))
                    row["order_state"] = float(np.log2(prev["state_error"] / row["state_error"]))
                print(f"  {scheme:13s} dt {dt:<7g} y error {row['y_error']:.2e}, state error {row['state_error']:.2e}"
                      f" (orders {row.get('order_y', float('nan')):.2f}, {row.get('order_state', float('nan')):.2f}),"
                      f" {sec:.1f} s {_counts(res)}", flush=True)
            rows.append(row)
            prev = row
    out = {"level": level, "Re": RE, "T": T, "amplitude": amplitude, "reference_dt": ref_dt,
           "errors": "relative: |y(T) - y_ref(T)| / |y_ref(T)| and ‖z(T) - z_ref(T)‖_M / ‖z_ref(T)‖_M",
           "runs": rows, "machine": machine()}
    _write(f"time_stepping_order_L{level}.json", out)
    return out


def demo(level: int, T: float = 20.0, semi_dt: float | None = None) -> dict:
    """(3) The demo's closed-loop part (:func:`run_closed_loop_experiment`, three runs) with each scheme."""
    from descriptorlqr.closed_loop import decay_rate, run_closed_loop_experiment, shedding_frequency
    from descriptorlqr.flows.schemes import default_step

    model = _model(level)
    path = OUT / f"time_stepping_K_L{level}.npz"
    if path.exists():
        with np.load(path) as f:
            K0, K = f["K0"], f["K"]
    else:
        t0 = time.perf_counter()
        K0 = model.sys.bernoulli().K0
        K = model.sys.lqr(lam=2.0, K0=K0, method="newton-adi").K
        print(f"K0 and K (lambda 2) in {time.perf_counter() - t0:.1f} s", flush=True)
        OUT.mkdir(parents=True, exist_ok=True)
        np.savez(path, K0=K0, K=K)
    gif_times = [float(t) for t in np.arange(0.0, min(T, 30.0) + 1e-9, 0.25)]
    snaps = sorted({min(25.0, T), *gif_times})  # as the demo
    rows = {}
    for scheme, dt in (("imex", default_step("imex")), ("semi-implicit", semi_dt or default_step("semi-implicit"))):
        t0 = time.perf_counter()
        runs = run_closed_loop_experiment(model, {"no feedback": None, "K0": K0, "K": K}, T=T, dt=dt,
                                          amplitude=1e-2, snapshot_times=snaps, scheme=scheme)
        sec = time.perf_counter() - t0
        rows[scheme] = {"dt": dt, "seconds": sec,
                        "runs": {k: {**r.decay(), "decay_rate": decay_rate(r), "omega": shedding_frequency(r),
                                     "wall_seconds": r.meta["wall_seconds"], **_counts(r)} for k, r in runs.items()}}
        print(f"  {scheme:13s} dt {dt:g}: {sec:.1f} s; " + ", ".join(
            f"{k}: final/peak {v['state_final_over_peak']:.2e}, decay {v['decay_rate']:.3f}"
            for k, v in rows[scheme]["runs"].items()), flush=True)
    ratio = rows["imex"]["seconds"] / rows["semi-implicit"]["seconds"]
    out = {"level": level, "Re": RE, "T": T, "amplitude": 1e-2, "schemes": rows, "imex_over_semi_implicit": ratio,
           "machine": machine()}
    print(f"run time imex / semi-implicit: {ratio:.2f}", flush=True)
    _write(f"time_stepping_demo_L{level}.json", out)
    return out


def _write(name: str, data: dict) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / name).write_text(json.dumps(data, indent=2))
    print(f"wrote {OUT / name}", flush=True)


def machine() -> dict:
    return {"platform": platform.platform(), "cpus": os.cpu_count(), "threads": os.environ.get("OMP_NUM_THREADS"),
            "date": time.strftime("%Y-%m-%d %H:%M")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["develop", "order", "largest", "demo"])
    ap.add_argument("--level", type=int, default=1)
    ap.add_argument("--T", type=float, default=None, help="largest: run length (default 12); demo: (default 20)")
    ap.add_argument("--ref-dt", type=float, default=0.005, help="largest: reference step (default 0.005)")
    ap.add_argument("--imex-dts", type=float, nargs="*", default=[0.005, 0.01, 0.02, 0.04, 0.08])
    ap.add_argument("--semi-dts", type=float, nargs="*", default=[0.01, 0.02, 0.04, 0.08, 0.16])
    ap.add_argument("--develop-T", type=float, default=40.0, help="time to develop the shedding (default 40)")
    args = ap.parse_args()
    if args.what == "develop":
        developed(args.level)
    elif args.what == "largest":
        largest(args.level, T=args.T or 12.0, window=0.5 * (args.T or 12.0), ref_dt=args.ref_dt,
                dts={"imex": args.imex_dts, "semi-implicit": args.semi_dts}, develop_T=args.develop_T)
    elif args.what == "order":
        order(args.level)
    else:
        demo(args.level, T=args.T or 20.0)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
