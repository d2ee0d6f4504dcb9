"""Figures 6 and 7: Newton convergence and ADI steps over Re (λ = 1) and over λ (Re = 100).

Tolerances as in the paper: Newton stops on the relative change of K (1e-8) and each ADI
run on the relative change of K (1e-7, line 9 of Algorithm 2) or on its residual.

The solves are one sweep (:mod:`descriptorlqr.sweep`): one after another by default, or on
``--workers N`` Dask workers (one BLAS thread each).  Each row keeps the Newton history the
figures need (residuals, K changes, ADI steps per Newton step) in ``OUT/sweep.json``; the same
command again resumes from it (only missing or failed rows run), ``--fresh`` starts over.  Each
row builds its own model and finds its own ``K0``, so the λ rows no longer share one model's
eigenvalue search and factorisations: the price of rows that can run anywhere.

    python examples/newton_over_re_and_lambda.py --level 1
    python examples/newton_over_re_and_lambda.py --level 1 --workers 2
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from descriptorlqr.plotting import plot_newton, save
from descriptorlqr.sweep import SweepTask, history_from_row, run_sweep


def _task(level: int, Re: float, lam: float, args) -> SweepTask:
    options = {"kchange_tol": args.kchange_tol, "adi_tol": 1e-12, "adi_kchange_tol": args.adi_tol, "maxiter": 40}
    return SweepTask(level=level, Re=Re, lam=lam, method="newton-adi", tol=1e-14, options=options)


def _curves(rows: dict, tasks: dict, name: str) -> tuple[dict, dict]:
    """The histories of the finished rows (for the figure) and their data, ``{value: ...}``; failures are said."""
    hists, data = {}, {}
    for value, task in tasks.items():
        row = rows[task.key]
        if row["status"] != "ok":
            data[value] = {"error": row["error"]}
            print(f"{name}={value}: FAILED {row['error']}")
            continue
        for warning in row["warnings"]:  # e.g. a tolerance below the rounding floor
            print(f"{name}={value}: {warning}")
        h = history_from_row(row)
        hists[f"{name}={value}"] = h
        data[value] = {"residuals": h.residuals, "kchange": [s["kchange"] for s in h.steps],
                       "adi_steps": [s["adi_steps"] for s in h.steps], "K0": h.K0_source}
        print(f"{name}={value}: {len(h.steps)} Newton steps, ADI {data[value]['adi_steps']}")
    return hists, data


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--level", type=int, default=1)
    ap.add_argument("--re", type=float, nargs="+", default=[100, 200, 300, 400, 500])
    ap.add_argument("--lams", type=float, nargs="+", default=[1e-3, 1e-2, 1e-1, 1, 1e1, 1e2, 1e3])
    ap.add_argument("--lambda-re", type=float, default=100.0, help="Re of the λ sweep (default 100)")
    ap.add_argument("--kchange-tol", type=float, default=1e-8)
    ap.add_argument("--adi-tol", type=float, default=1e-7)
    ap.add_argument("--workers", type=int, default=0, help="Dask workers (default 0: one row after another here)")
    ap.add_argument("--fresh", action="store_true", help="start over: remove OUT/sweep.json first")
    ap.add_argument("--out", default="out/examples/newton")
    args = ap.parse_args(argv)
    out = Path(args.out)
    over_re = {f"{Re:g}": _task(args.level, Re, 1.0, args) for Re in args.re}
    over_lambda = {f"{lam:g}": _task(args.level, args.lambda_re, lam, args) for lam in args.lams}
    if args.fresh:
        (out / "sweep.json").unlink(missing_ok=True)
    try:
        result = run_sweep([*over_re.values(), *over_lambda.values()], out / "sweep.json", workers=args.workers)
    except ValueError as exc:  # e.g. OUT/sweep.json holds rows of other parameters
        raise SystemExit(f"newton_over_re_and_lambda: {exc} (--fresh starts over)") from None
    data = {}
    hists, data["over_re"] = _curves(result.rows, over_re, "Re")
    save(plot_newton(hists, title=f"Influence of Re (λ = 1, level {args.level}; Figure 6)"), out / "figure6.png")
    hists, data["over_lambda"] = _curves(result.rows, over_lambda, "λ")
    save(plot_newton(hists, title=f"Influence of λ (Re = {args.lambda_re:g}, level {args.level}; Figure 7)"),
         out / "figure7.png")
    (out / "figures6_7.json").write_text(json.dumps(data, indent=2))
    print(f"wrote {out}/figure6.png, figure7.png, figures6_7.json; the rows in {result.path}")
    return data


if __name__ == "__main__":
    main()
