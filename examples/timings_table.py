"""Table 2: total time of the feedback computation over (level, Re), λ = 1, next to the paper's.

    python examples/timings_table.py --levels 1 2 --re 100 200 300 400 500 --method radi
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from descriptorlqr import von_karman
from descriptorlqr.flows.paper import PAPER_TABLE2

PAPER_RE = sorted(PAPER_TABLE2[1])


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--levels", type=int, nargs="+", default=[1])
    ap.add_argument("--re", type=float, nargs="+", default=PAPER_RE)
    ap.add_argument("--method", default="newton-adi", choices=["newton-adi", "radi"])
    ap.add_argument("--out", default="out/examples/table2")
    args = ap.parse_args(argv)
    data = {}
    for level in args.levels:
        for Re in args.re:
            sys = von_karman(level=level, Re=Re).sys
            t0 = time.perf_counter()
            res = sys.lqr(lam=1.0, method=args.method, on_failure="warn")
            data[f"{level},{Re:g}"] = {"seconds": time.perf_counter() - t0, "residual": res.history.final_residual}
            print(f"level {level}, Re {Re:g}: {data[f'{level},{Re:g}']['seconds']:.1f} s")
    head = "| level | " + " | ".join(f"Re {r:g} (ours / paper)" for r in args.re) + " |"
    lines = [head, "|" + "---|" * (len(args.re) + 1)]
    for level in args.levels:
        cells = []
        for Re in args.re:
            ours = data[f"{level},{Re:g}"]["seconds"]
            paper = PAPER_TABLE2.get(level, {}).get(int(Re))
            cells.append(f"{ours:.1f} / {paper:.1e}" if paper else f"{ours:.1f} / -")
        lines.append(f"| {level} | " + " | ".join(cells) + " |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    header = f"Method: {args.method}, tol 1e-10 (relative residual)\n\n"
    (out / "table2.md").write_text(header + "\n".join(lines) + "\n")
    (out / "table2.json").write_text(json.dumps(data, indent=2))
    print("\n".join(lines))
    return data


if __name__ == "__main__":
    main()
