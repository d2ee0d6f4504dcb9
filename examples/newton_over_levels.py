"""Figure 8: Newton convergence and ADI steps over refinement levels (Re = 500, λ = 1).

    python examples/newton_over_levels.py --levels 1 2 3
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from descriptorlqr import von_karman
from descriptorlqr.plotting import plot_newton, save


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--levels", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--re", type=float, default=500.0)
    ap.add_argument("--tol", type=float, default=1e-10)
    ap.add_argument("--out", default="out/examples/levels")
    args = ap.parse_args(argv)
    hists, data = {}, {}
    for level in args.levels:
        model = von_karman(level=level, Re=args.re)
        res = model.sys.lqr(lam=1.0, method="newton-adi", tol=args.tol, on_failure="warn")
        h = res.history
        hists[f"level {level} (n_v={model.sys.n_v})"] = h
        data[str(level)] = {"n_v": model.sys.n_v, "residuals": h.residuals,
                            "adi_steps": [s["adi_steps"] for s in h.steps], "seconds": h.timings}
        print(f"level {level}: {len(h.steps)} Newton steps, final residual {h.final_residual:.1e}")
    out = Path(args.out)
    save(plot_newton(hists, title=f"Influence of the refinement level (Re = {args.re:g}, λ = 1; Figure 8)"),
         out / "figure8.png")
    (out / "figure8.json").write_text(json.dumps(data, indent=2))
    print(f"wrote {out}/figure8.png and figure8.json")
    return data


if __name__ == "__main__":
    main()
