"""Time the LQR solvers over refinement levels and Reynolds numbers (the Table 2 grid).

The grid runs through the sweep (:mod:`descriptorlqr.sweep`) with ``isolate=True``: each (level,
Re, criterion, method) row is solved in a fresh Python process, so that its peak memory is its
own (model, solve and interpreter), one row after another by default (with every core's BLAS
threads, as before) or on ``--workers N`` Dask workers with one BLAS thread each (rows then share
the machine: compare their times only with rows of the same setting).  The sweep file
``out/benchmarks/lqr_levels_sweep.json`` (the K files in ``lqr_levels_sweep_K/``) makes the
benchmark resumable: the same command again runs only the rows missing or failed; ``--fresh``
starts over.  The machine-speed figures (:func:`provenance`) are measured once per command,
before its first row, and recorded with each row it ran.

Two stopping criteria: ``residual`` (relative Riccati residual 1e-10, all methods) and
``kchange`` (the paper's: relative K change 1e-8 with ADI K change 1e-7, the Newton methods).
Results go to ``out/benchmarks/lqr_levels.json`` and a Markdown table beside it, with the
paper's Table 2 times (Newton–ADI in MATLAB, 12 cores), the time ratios of the methods on the
same runs, and every K's distance to the exact Newton–ADI K at residual 1e-10.

    python benchmarks/lqr_levels.py --levels 1 2 --re 100 300 500
    python benchmarks/lqr_levels.py --levels 1 2 --re 100 300 500 --workers 2
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from descriptorlqr.flows.paper import PAPER_TABLE2
from descriptorlqr.sweep import SweepTask, run_sweep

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


def grid(levels, res, methods, criteria, lam: float, tol: float, backend: str, kchange_tol: float) -> dict:
    """``{key: (task, method, criterion)}`` of the grid (RADI has no Newton steps: residual criterion only)."""
    rows = {}
    for level in levels:
        for Re in res:
            for criterion, method in [(c, m) for c in criteria for m in methods]:
                name, extra = METHODS[method]
                if criterion == "kchange":
                    if name != "newton-adi":
                        continue
                    extra = {**extra, "kchange_tol": kchange_tol}  # the paper's: K change 1e-8, ADI K change 1e-7
                    if extra["adi_tol"] == "exact":  # inexact Newton keeps its forcing rule for the ADI
                        extra["adi_kchange_tol"] = 1e-7
                task = SweepTask(level=level, Re=Re, lam=lam, method=name, tol=tol, backend=backend, options=extra)
                rows[task.key] = (task, method, criterion)
    return rows


def table_row(row: dict, method: str, criterion: str, folder: Path, note: dict) -> dict:
    """The benchmark's row (its fields as before the sweep) of a finished sweep row."""
    task, h = SweepTask.from_params(row["params"]), row["history"]
    return {
        "level": task.level, "Re": task.Re, "method": method, "lam": task.lam, "tol": task.tol,
        "kchange_tol": dict(task.options).get("kchange_tol"), "criterion": criterion,
        "K_file": str(folder / row["K_file"]), "backend": row["backend"], "n_v": row["n_v"], "n_p": row["n_p"],
        "model_seconds": row["seconds"]["model"], "lqr_seconds": row["seconds"]["lqr"], "phases": h["timings"],
        "newton_steps": len(h["steps"]), "adi_steps": [s["adi_steps"] for s in h["steps"]],
        "residuals": h["residuals"], "final_residual": h["final_residual"], "converged": h["converged"],
        "K0": h["K0_source"], "factorizations": h["solver"]["factorizations"], "solver": h["solver"],
        "peak_rss_bytes": row["peak_rss_bytes"], "closed_loop_max_real": row["closed_loop_max_real"],
        "worker": row["worker"], "threads": row["threads"], **note,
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


def main(argv: list[str] | None = None) -> int:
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
    ap.add_argument("--workers", type=int, default=0,
                    help="Dask workers, one BLAS thread each (default 0: one row after another, every core)")
    ap.add_argument("--fresh", action="store_true", help="start over: remove the sweep file of --out first")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if args.tables_only:
        rows = json.loads(out.with_suffix(".json").read_text())
        out.with_suffix(".md").write_text(markdown(rows) + "\n")
        print(markdown(rows))
        return 0
    labels = grid(args.levels, args.re, args.methods, args.criteria, args.lam, args.tol, args.backend,
                  args.kchange_tol)
    sweep_file = out.with_name(out.name + "_sweep.json")
    if args.fresh:
        sweep_file.unlink(missing_ok=True)

    def tables() -> None:
        """lqr_levels.json and .md from the finished rows of the sweep file, in the grid's order."""
        data = json.loads(sweep_file.read_text())
        rows = [table_row(r, *labels[k][1:], sweep_file.parent, data["runs"][r["run"]]["note"])
                for k, r in data["rows"].items() if r["status"] == "ok"]
        out.with_suffix(".json").write_text(json.dumps(rows, indent=2))
        out.with_suffix(".md").write_text(markdown(rows) + "\n")

    def finished(row: dict) -> None:
        _, method, criterion = labels[row["key"]]
        where = f"level {row['params']['level']} Re {row['params']['Re']:g} {method} ({criterion})"
        if row["status"] != "ok":
            print(f"{where}: FAILED {row['error']}", flush=True)
            return
        r = table_row(row, method, criterion, sweep_file.parent, {})
        print(f"{where}: {r['lqr_seconds']:.1f} s, residual {r['final_residual']:.1e}, {r['newton_steps']} Newton / "
              f"{sum(r['adi_steps'])} ADI, peak {r['peak_rss_bytes'] / 2**30:.2f} GiB", flush=True)
        tables()

    try:
        result = run_sweep([task for task, _, _ in labels.values()], sweep_file, workers=args.workers, save_K=True,
                           isolate=True, on_row=finished, note=provenance())
    except ValueError as exc:  # e.g. a sweep file of another grid
        raise SystemExit(f"lqr_levels: {exc} (--fresh starts over)") from None
    tables()
    print(f"{len(result.ran)} rows run, {len(result.kept)} kept from {sweep_file}, {len(result.failed)} failed; "
          f"wrote {out.with_suffix('.json')} and {out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
