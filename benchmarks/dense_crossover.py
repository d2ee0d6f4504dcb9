"""Where ``method='auto'`` should switch from the dense CARE to RADI: both timed over the system size.

Two kinds of system: random ODEs (dense ``A``, the worst case for the sparse solvers) and the
Oseen problem on the unit square (sparse Taylor–Hood matrices, like the flows), each with a few
unstable modes, and the flow's level 0 (Re 500) for the size where the issue saw dense lose.
Every timing includes what ``lqr`` does for the method: the eigen-analysis and ``K0``, the
solve, the certificate and the closed-loop check.

    python benchmarks/dense_crossover.py

Writes ``out/benchmarks/dense_crossover.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from lqr_levels import provenance  # noqa: E402


def systems(flow_level: int | None):
    from descriptorlqr import synthetic

    for n in (50, 100, 200, 300, 400, 600):
        yield "random ODE", lambda n=n: synthetic.random_ode(n, unstable=[0.3, 0.2 + 1j], seed=1)
    for refine, growth in ((1, 3.0), (2, 3.0), (3, 3.0)):
        yield "Oseen square", lambda r=refine, g=growth: synthetic.oseen_square(r, growth=g)
    if flow_level is not None:
        from descriptorlqr import von_karman

        yield f"flow level {flow_level}, Re 500", lambda: von_karman(level=flow_level, Re=500.0).sys


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", nargs="+", default=["dense", "radi"])
    ap.add_argument("--flow-level", type=int, default=0, help="flow level to add (default 0; -1: none)")
    ap.add_argument("--out", default="out/benchmarks/dense_crossover")
    args = ap.parse_args()
    rows = []
    lines = ["| system | states | " + " | ".join(f"{m} [s] (certified)" for m in args.methods) + " |",
             "|" + "---|" * (2 + len(args.methods))]
    for kind, build in systems(None if args.flow_level < 0 else args.flow_level):
        cells = []
        row = {"system": kind}
        for method in args.methods:
            sys_ = build()  # a fresh system: no factorisation or projection cached from another method
            row["states"] = sys_.nstates
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = sys_.lqr(lam=1.0, method=method, on_failure="warn")
            row[method] = {"seconds": time.perf_counter() - t0, "certified": res.history.certified_residual,
                           "phases": res.history.timings}
            cells.append(f"{row[method]['seconds']:.2f} ({res.history.certified_residual:.0e})")
        rows.append(row)
        lines.append(f"| {kind} | {row['states']} | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    meta = provenance()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"provenance": meta, "rows": rows}, indent=1))
    out.with_suffix(".md").write_text(f"Commit {meta['commit']}, {meta['date']}, machine {meta['machine']}\n\n"
                                      + "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
