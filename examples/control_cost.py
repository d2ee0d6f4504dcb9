"""Figure 12: initial control cost ‖u_w‖² = wᵀKᵀK w over Re and λ.

    python examples/control_cost.py --level 1
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from descriptorlqr import von_karman  # noqa: E402
from descriptorlqr.plotting import save  # noqa: E402


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--level", type=int, default=1)
    ap.add_argument("--re", type=float, nargs="+", default=[100, 200, 300, 400, 500])
    ap.add_argument("--lams", type=float, nargs="+", default=[1e-2, 1e-1, 1, 1e1, 1e2])
    ap.add_argument("--method", default="radi", choices=["newton-adi", "radi"])
    ap.add_argument("--out", default="out/examples/control_cost")
    args = ap.parse_args(argv)
    cost = {}
    for Re in args.re:
        model = von_karman(level=args.level, Re=Re)
        for lam in args.lams:
            K = model.sys.lqr(lam=lam, method=args.method, on_failure="warn").K
            cost[(Re, lam)] = float(np.sum((K @ model.w) ** 2))
            print(f"Re={Re:g}, λ={lam:g}: ‖K w‖² = {cost[(Re, lam)]:.4e}")
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for lam in args.lams:
        ax1.semilogy(args.re, [cost[(r, lam)] for r in args.re], "o-", label=f"λ={lam:g}")
    for Re in args.re:
        ax2.loglog(args.lams, [cost[(Re, lam)] for lam in args.lams], "o-", label=f"Re={Re:g}")
    ax1.set_xlabel("Re")
    ax2.set_xlabel("λ")
    for ax in (ax1, ax2):
        ax.set_ylabel("‖K w‖²")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle(f"Initial control cost, level {args.level} (Figure 12)")
    out = Path(args.out)
    save(fig, out / "figure12.png")
    data = {f"{r:g},{lam:g}": c for (r, lam), c in cost.items()}
    (out / "figure12.json").write_text(json.dumps(data, indent=2))
    print(f"wrote {out}/figure12.png and figure12.json")
    return data


if __name__ == "__main__":
    main()
