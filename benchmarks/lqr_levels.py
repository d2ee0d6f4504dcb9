"""Time the LQR solvers over refinement levels and Reynolds numbers (the Table 2 grid).

Each (level, Re, criterion, method) runs in a fresh subprocess so that peak memory is its own.
Two stopping criteria: ``residual`` (relative Riccati residual 1e-10, all methods) and
``kchange`` (the paper's: relative K change 1e-8 with ADI K change 1e-7, the Newton methods).
Results go to ``out/benchmarks/lqr_levels.json`` and a Markdown table beside it, with the
paper's Table 2 times (Newton–ADI in MATLAB, 12 cores), the time ratios of the methods on the
same runs, and every K's distance to the exact Newton–ADI K at residual 1e-10.

    python benchmarks/lqr_levels.py --levels 1 2 --re 100 300 500
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from descriptorlqr.flows.paper import PAPER_TABLE2

K_DIR = Path("out/benchmarks/K")

#: Benchmark name -> (``lqr`` method, keyword arguments).
METHODS = {
    "newton-adi": ("newton-adi", {"adi_tol": "exact"}),
    "inexact-newton": ("newton-adi", {"adi_tol": "quadratic"}),
    "radi": ("radi", {}),
    "radi-hamiltonian": ("radi", {"shifts": "hamiltonian"}),
}
#: The methods of the Table-2 grid (``radi-hamiltonian`` on request).
DEFAULT_METHODS = ["newton-adi", "inexact-newton", "radi"]


def machine_speed() -> dict:
    """Speed of this machine right now (about 1 s): memory bandwidth, matmul rate and a sparse solve.

    The benchmark VM shares its host.  In one session the same level-1 run took 2.8-3.0 s, and
    an hour later 3.9-5.0 s with the same solve counts, while a fixed 9-column PARDISO solve went
    from 4.1 to 10.4 ms.  ``sparse_solve_ms`` (SuperLU, 2D Laplacian, 22 500 unknowns, one
    right-hand side) is the number closest to the solvers' work; rows whose ``machine`` numbers
    differ are not comparable.
    """
    a, b, c = (np.full(8_000_000, 1.0) for _ in range(3))  # 64 MB each, touched before timing
    t0 = time.perf_counter()
    for _ in range(10):
        np.add(a, b, out=c)
    stream = 10 * 3 * a.nbytes / (time.perf_counter() - t0) / 1e9
    m = np.full((1000, 1000), 0.5)
    m @ m
    t0 = time.perf_counter()
    for _ in range(4):
        m @ m
    gflops = 4 * 2e9 / (time.perf_counter() - t0) / 1e9
    n = 150
    lap1 = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(n, n))
    lu = spla.splu(sp.csc_matrix(sp.kronsum(lap1, lap1)))
    rhs = np.ones(n * n)
    lu.solve(rhs)
    t0 = time.perf_counter()
    for _ in range(50):
        lu.solve(rhs)
    solve_ms = (time.perf_counter() - t0) / 50 * 1e3
    return {"stream_GBs": round(stream, 2), "matmul_GFLOPs": round(gflops, 1), "sparse_solve_ms": round(solve_ms, 3)}


def provenance() -> dict:
    """Commit, date, core count and :func:`machine_speed` of this run."""
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=Path(__file__).parent).stdout.strip() or "unknown"
    return {"commit": commit, "date": datetime.date.today().isoformat(), "cores": os.cpu_count(),
            "machine": machine_speed()}


def run_single(level: int, Re: float, method: str, lam: float, tol: float, backend: str,
               kchange_tol: float | None = None) -> dict:
    from descriptorlqr import von_karman

    t0 = time.perf_counter()
    model = von_karman(level=level, Re=Re, backend=backend)
    t_model = time.perf_counter() - t0
    t0 = time.perf_counter()
    name, extra = METHODS[method]
    if kchange_tol and name == "newton-adi":  # the paper's criteria: K change 1e-8, ADI K change 1e-7
        extra = {**extra, "kchange_tol": kchange_tol}
        if extra["adi_tol"] == "exact":  # inexact Newton keeps its forcing rule for the ADI
            extra["adi_kchange_tol"] = 1e-7
    res = model.sys.lqr(lam=lam, method=name, tol=tol, on_failure="warn", **extra)
    t_lqr = time.perf_counter() - t0
    h = res.history
    criterion = "kchange" if kchange_tol and name == "newton-adi" else "residual"
    kfile = K_DIR / f"l{level}_re{Re:g}_{method}_{criterion}.npy"
    kfile.parent.mkdir(parents=True, exist_ok=True)
    np.save(kfile, res.K)
    return {
        "level": level, "Re": Re, "method": method, "lam": lam, "tol": tol, "kchange_tol": kchange_tol,
        "criterion": criterion, "K_file": str(kfile),
        "backend": model.sys.operator.backend,
        "n_v": model.sys.n_v, "n_p": model.sys.n_p, "model_seconds": t_model, "lqr_seconds": t_lqr,
        "phases": h.timings, "newton_steps": len(h.steps), "adi_steps": [s["adi_steps"] for s in h.steps],
        "residuals": h.residuals, "final_residual": h.final_residual, "converged": h.converged,
        "K0": h.K0_source, "factorizations": h.solver["factorizations"], "solver": h.solver,
        "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        "closed_loop_max_real": float(res.E.real.max()),
        **provenance(),
    }


def _reference_K(rows: list[dict], level: int, Re: float):
    key = (level, Re, "newton-adi", "residual")
    ref = [r for r in rows if (r["level"], r["Re"], r["method"], r["criterion"]) == key]
    return np.load(ref[0]["K_file"]) if ref and Path(ref[0]["K_file"]).exists() else None


def ratio_table(rows: list[dict]) -> str:
    """Times of every method relative to exact newton-adi on the same (level, Re, criterion)."""
    base = {(r["level"], r["Re"], r["criterion"]): r["lqr_seconds"] for r in rows if r["method"] == "newton-adi"}
    methods = sorted({r["method"] for r in rows})
    lines = ["| level | Re | criterion | " + " | ".join(f"{m} / newton-adi" for m in methods) + " |",
             "|" + "---|" * (3 + len(methods))]
    for key in sorted(base):
        cells = []
        for m in methods:
            t = [r["lqr_seconds"] for r in rows if (r["level"], r["Re"], r["criterion"]) == key and r["method"] == m]
            cells.append(f"{t[0] / base[key]:.2f}" if t else "-")
        lines.append(f"| {key[0]} | {key[1]:g} | {key[2]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown(rows: list[dict]) -> str:
    lines = ["| level | n_v | Re | criterion | method | total LQR [s] | paper [s] | paper / ours | Newton | "
             "ADI steps | residual | K vs exact | factorizations | peak RSS [GiB] |", "|" + "---|" * 14]
    for r in rows:
        paper = PAPER_TABLE2.get(r["level"], {}).get(int(r["Re"]))
        ratio = f"{paper / r['lqr_seconds']:.0f}x" if paper else "-"
        Kref = _reference_K(rows, r["level"], r["Re"])
        if Kref is not None and Path(r["K_file"]).exists():
            dist = f"{np.linalg.norm(np.load(r['K_file']) - Kref) / np.linalg.norm(Kref):.1e}"
        else:
            dist = "-"
        lines.append(f"| {r['level']} | {r['n_v']} | {r['Re']:g} | {r['criterion']} | {r['method']} | "
                     f"{r['lqr_seconds']:.1f} | {paper if paper else '-'} | {ratio} | {r['newton_steps']} | "
                     f"{sum(r['adi_steps'])} | {r['final_residual']:.1e} | {dist} | {r['factorizations']} | "
                     f"{r['peak_rss_bytes'] / 2**30:.2f} |")
    return ("\n".join(lines) + "\n\nTime ratios on the same runs (same machine, same command):\n\n" + ratio_table(rows)
            + "\n\nResidual histories (relative residual per Newton step) are in the JSON beside this file.")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--levels", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--re", type=float, nargs="+", default=[100, 200, 300, 400, 500])
    ap.add_argument("--methods", nargs="+", default=DEFAULT_METHODS, choices=list(METHODS))
    ap.add_argument("--criteria", nargs="+", default=["residual", "kchange"], choices=["residual", "kchange"])
    ap.add_argument("--lam", type=float, default=1.0)
    ap.add_argument("--tol", type=float, default=1e-10)
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--out", default="out/benchmarks/lqr_levels")
    ap.add_argument("--kchange-tol", type=float, default=1e-8,
                    help="relative K change of the kchange criterion (the paper's 1e-8)")
    ap.add_argument("--tables-only", action="store_true", help="rebuild the Markdown tables from the JSON")
    ap.add_argument("--single", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.tables_only:
        rows = json.loads(Path(args.out).with_suffix(".json").read_text())
        Path(args.out).with_suffix(".md").write_text(markdown(rows) + "\n")
        print(markdown(rows))
        return 0
    if args.single:
        kchange = args.kchange_tol if args.criteria == ["kchange"] else None
        print(json.dumps(run_single(args.levels[0], args.re[0], args.methods[0], args.lam, args.tol, args.backend,
                                    kchange)))
        return 0
    rows = []
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for level in args.levels:
        for Re in args.re:
            for criterion, method in [(c, m) for c in args.criteria for m in args.methods]:
                if criterion == "kchange" and METHODS[method][0] != "newton-adi":
                    continue  # RADI has no Newton steps: residual criterion only
                cmd = [sys.executable, __file__, "--single", "--levels", str(level), "--re", str(Re),
                       "--methods", method, "--lam", str(args.lam), "--tol", str(args.tol), "--backend", args.backend,
                       "--criteria", criterion, "--kchange-tol", str(args.kchange_tol)]
                proc = subprocess.run(cmd, capture_output=True, text=True)
                if proc.returncode != 0:
                    print(f"level {level} Re {Re:g} {method} ({criterion}): FAILED\n{proc.stderr[-2000:]}", flush=True)
                    continue
                row = json.loads(proc.stdout.strip().splitlines()[-1])
                rows.append(row)
                print(f"level {level} Re {Re:g} {method} ({criterion}): {row['lqr_seconds']:.1f} s, residual "
                      f"{row['final_residual']:.1e}, {row['newton_steps']} Newton / {sum(row['adi_steps'])} ADI, "
                      f"peak {row['peak_rss_bytes'] / 2**30:.2f} GiB", flush=True)
                out.with_suffix(".json").write_text(json.dumps(rows, indent=2))
                out.with_suffix(".md").write_text(markdown(rows) + "\n")
    print(f"wrote {out.with_suffix('.json')} and {out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
