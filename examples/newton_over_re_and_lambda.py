"""Figures 6 and 7: Newton convergence and ADI steps over Re (λ = 1) and over λ (Re = 100).

Tolerances as in the paper: Newton stops on the relative change of K (1e-8) and each ADI
run on the relative change of K (1e-7, line 9 of Algorithm 2) or on its residual.

    python examples/newton_over_re_and_lambda.py --level 1
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from descriptorlqr import von_karman
from descriptorlqr.plotting import plot_newton, save


def _run(sys, lam, args):
    res = sys.lqr(lam=lam, method="newton-adi", tol=1e-14, kchange_tol=args.kchange_tol, adi_tol=1e-12,
                  adi_kchange_tol=args.adi_tol, maxiter=40, on_failure="warn")
    h = res.history
    return h, {"residuals": h.residuals, "kchange": [s["kchange"] for s in h.steps],
               "adi_steps": [s["adi_steps"] for s in h.steps], "K0": h.K0_source}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--level", type=int, default=1)
    ap.add_argument("--re", type=float, nargs="+", default=[100, 200, 300, 400, 500])
    ap.add_argument("--lams", type=float, nargs="+", default=[1e-3, 1e-2, 1e-1, 1, 1e1, 1e2, 1e3])
    ap.add_argument("--lambda-re", type=float, default=100.0, help="Re of the λ sweep (default 100)")
    ap.add_argument("--kchange-tol", type=float, default=1e-8)
    ap.add_argument("--adi-tol", type=float, default=1e-7)
    ap.add_argument("--out", default="out/examples/newton")
    args = ap.parse_args(argv)
    out = Path(args.out)
    data = {"over_re": {}, "over_lambda": {}}
    hists = {}
    for Re in args.re:
        h, d = _run(von_karman(level=args.level, Re=Re).sys, 1.0, args)
        hists[f"Re={Re:g}"], data["over_re"][f"{Re:g}"] = h, d
        print(f"Re={Re:g}: {len(h.steps)} Newton steps, ADI {d['adi_steps']}")
    save(plot_newton(hists, title=f"Influence of Re (λ = 1, level {args.level}; Figure 6)"), out / "figure6.png")
    sys = von_karman(level=args.level, Re=args.lambda_re).sys
    hists = {}
    for lam in args.lams:
        h, d = _run(sys, lam, args)
        hists[f"λ={lam:g}"], data["over_lambda"][f"{lam:g}"] = h, d
        print(f"λ={lam:g}: {len(h.steps)} Newton steps, ADI {d['adi_steps']}")
    save(plot_newton(hists, title=f"Influence of λ (Re = {args.lambda_re:g}, level {args.level}; Figure 7)"),
         out / "figure7.png")
    (out / "figures6_7.json").write_text(json.dumps(data, indent=2))
    print(f"wrote {out}/figure6.png, figure7.png, figures6_7.json")
    return data


if __name__ == "__main__":
    main()
