"""One large-level LQR run (levels 4-6) with phases, residual history and sampled peak memory.

    python benchmarks/large_level.py --level 6 --re 500 --method radi --memory-budget-gib 9

    python benchmarks/large_level.py --level 6 --method inexact-newton --warm-start-level 4

The model (mesh, steady state, linearisation) is built first and timed separately; the LQR
run keeps only ``K`` (``factor=False``) and writes a checkpoint, so a killed run resumes
with the same command.  ``--warm-start-level`` first solves a coarser level with RADI and
starts the Newton method from that feedback, transferred to the fine mesh (the coarse model and
solve are timed apart).  Results: ``out/benchmarks/large_level<L>_re<Re>_<method>[_warm<l>].json``.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from pathlib import Path


def _rss_bytes() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) * 1024
    return 0


class PeakMemory:
    """Samples the resident set size every 0.2 s (ru_maxrss would include the model build)."""

    def __init__(self):
        self.peak = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.wait(0.2):
            self.peak = max(self.peak, _rss_bytes())

    def __enter__(self):
        self.peak = _rss_bytes()
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--level", type=int, default=6)
    ap.add_argument("--re", type=float, default=500.0)
    ap.add_argument("--method", choices=["radi", "inexact-newton", "newton-adi"], default="radi",
                    help="a method of benchmarks/lqr_levels.py")
    ap.add_argument("--lam", type=float, default=1.0)
    ap.add_argument("--tol", type=float, default=1e-10)
    ap.add_argument("--memory-budget-gib", type=float, default=None, help="factor-cache budget (default: automatic)")
    ap.add_argument("--warm-start-level", type=int, default=None,
                    help="Newton methods: K0 is the RADI feedback of this coarser level, transferred "
                         "to the mesh of --level (descriptorlqr.flows.transfer)")
    ap.add_argument("--out", default="out/benchmarks")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")

    from lqr_levels import METHODS, provenance  # the same method names and options as the grid benchmark

    from descriptorlqr import von_karman

    method, options = METHODS[args.method]
    if args.warm_start_level is not None and (method == "radi" or args.warm_start_level >= args.level):
        ap.error("--warm-start-level needs a Newton method (RADI computes its own K0) and a coarser level")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    warm_tag = "" if args.warm_start_level is None else f"_warm{args.warm_start_level}"
    stem = out / f"large_level{args.level}_re{args.re:g}_{args.method}{warm_tag}"
    budget = None if args.memory_budget_gib is None else int(args.memory_budget_gib * 2**30)
    warm = None
    if args.warm_start_level is not None:
        t0 = time.perf_counter()
        coarse = von_karman(level=args.warm_start_level, Re=args.re)
        t_coarse_model = time.perf_counter() - t0
        t0 = time.perf_counter()
        coarse_res = coarse.sys.lqr(lam=args.lam, tol=args.tol, method="radi", factor=False)
        warm = {"level": args.warm_start_level, "n_v": coarse.sys.n_v, "model_seconds": t_coarse_model,
                "lqr_seconds": time.perf_counter() - t0, "residual": coarse_res.history.final_residual}
        coarse.sys.operator.clear()
        print(f"warm start: level {warm['level']} (n_v {warm['n_v']}) model {t_coarse_model:.0f} s, "
              f"RADI {warm['lqr_seconds']:.0f} s, residual {warm['residual']:.1e}", flush=True)
    with PeakMemory() as model_mem:
        t0 = time.perf_counter()
        model = von_karman(level=args.level, Re=args.re, memory_budget=budget)
        t_model = time.perf_counter() - t0
    sys = model.sys
    print(f"level {args.level}: n_v {sys.n_v}, n_p {sys.n_p}, model {t_model:.0f} s "
          f"({ {k: round(v, 1) for k, v in model.timings.items()} }), peak {model_mem.peak / 2**30:.2f} GiB, "
          f"cache budget {sys.operator.memory_budget / 2**30:.1f} GiB", flush=True)
    kwargs = {"method": method, **options}
    if warm is not None:
        from descriptorlqr.flows.transfer import transfer_feedback

        t0 = time.perf_counter()
        kwargs["K0"] = transfer_feedback(coarse_res.K, coarse, model)
        warm["transfer_seconds"] = time.perf_counter() - t0
        del coarse, coarse_res
    with PeakMemory() as lqr_mem:
        t0 = time.perf_counter()
        res = sys.lqr(lam=args.lam, tol=args.tol, verbose=True, factor=False, on_failure="warn",
                      checkpoint=stem.with_suffix(".ckpt.npz"), **kwargs)
        t_lqr = time.perf_counter() - t0
    h = res.history
    row = {
        "level": args.level, "Re": args.re, "method": args.method, "n_v": sys.n_v, "n_p": sys.n_p,
        "model_seconds": t_model, "model_timings": model.timings, "lqr_seconds": t_lqr, "phases": h.timings,
        "converged": h.converged, "final_residual": h.final_residual, "K0": h.K0_source,
        "steps": [{k: v for k, v in s.items() if k != "radi_residuals"} for s in h.steps],
        "radi_residuals": h.steps[-1].get("radi_residuals"), "shift_memory": h.shift_memory,
        "solver": h.solver, "model_peak_rss_bytes": model_mem.peak, "lqr_peak_rss_bytes": lqr_mem.peak,
        "closed_loop_max_real": float(res.E.real.max()), "warm_start": warm, **provenance(),
    }
    stem.with_suffix(".json").write_text(json.dumps(row, indent=2, default=float))
    print(f"LQR {t_lqr:.0f} s ({ {k: round(v, 1) for k, v in h.timings.items()} }), residual "
          f"{h.final_residual:.2e}, peak {lqr_mem.peak / 2**30:.2f} GiB, max Re(E) {row['closed_loop_max_real']:.3f}; "
          f"wrote {stem.with_suffix('.json')}", flush=True)
    return 0 if h.converged else 1


if __name__ == "__main__":
    raise SystemExit(main())
