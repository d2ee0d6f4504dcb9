"""What the certificate costs on the flow, and whether K moved: this code against a baseline checkout.

For each level and method, one subprocess runs ``lqr`` with this checkout (phases: initial
feedback, shifts, the iteration, the certificate, the closed-loop check) and, with
``--baseline-tree``, one runs the same problem with the other checkout, one after the other in
the same command, so that the time ratio is measured at one machine speed (recorded beside it).
The K of both are compared.

    python benchmarks/certificate_cost.py --levels 1 4 --re 500 --methods radi newton-adi \\
        --baseline-tree ../baseline

Writes ``out/benchmarks/certificate_cost.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from lqr_levels import provenance  # noqa: E402

#: One run: ``python -c RUN level Re method lam K_file`` prints a JSON row.
RUN = r"""
import json, resource, sys, time, warnings
import numpy as np
from descriptorlqr import von_karman
warnings.simplefilter("ignore")
level, Re, method, lam, kfile = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3], float(sys.argv[4]), sys.argv[5]
model = von_karman(level=level, Re=Re)
extra = {"adi_tol": "quadratic"} if method == "newton-adi" else {}
t0 = time.perf_counter()
res = model.sys.lqr(lam=lam, method=method, on_failure="warn", **extra)
seconds = time.perf_counter() - t0
np.save(kfile, res.K)
h = res.history
print(json.dumps({"seconds": seconds, "phases": h.timings, "converged": bool(h.converged),
                  "residual": float(h.final_residual), "certified": float(getattr(h, "certified_residual", np.nan)),
                  "certificate": getattr(h, "certificate", {}), "closed_loop": getattr(h, "closed_loop", {}),
                  "steps": [s["adi_steps"] for s in h.steps], "n_v": model.sys.n_v,
                  "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))
"""


def run(tree: Path, level: int, Re: float, method: str, lam: float, kfile: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.run([sys.executable, "-c", RUN, str(level), str(Re), method, str(lam), str(kfile)],
                          capture_output=True, text=True, env=env, cwd=tree)
    if proc.returncode != 0:
        raise RuntimeError(f"level {level} {method} in {tree} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--levels", type=int, nargs="+", default=[1, 4])
    ap.add_argument("--re", type=float, default=500.0)
    ap.add_argument("--lam", type=float, default=1.0)
    ap.add_argument("--methods", nargs="+", default=["radi", "newton-adi"], choices=["radi", "newton-adi"])
    ap.add_argument("--baseline-tree", type=Path)
    ap.add_argument("--out", default="out/benchmarks/certificate_cost")
    args = ap.parse_args()
    here = Path(__file__).resolve().parents[1]
    out = Path(args.out).resolve()
    (out.parent / "K").mkdir(parents=True, exist_ok=True)
    rows = []
    lines = ["| level | method | LQR [s] | certificate [s] | share | closed loop [s] | initial feedback [s] | "
             "baseline LQR [s] | ratio | ‖K − K_baseline‖/‖K_baseline‖ | certified | iteration |", "|" + "---|" * 12]
    for level in args.levels:
        for method in args.methods:
            if level >= 4 and method == "newton-adi":
                continue  # RADI only on the large levels (the guide: Newton-ADI is slow there)
            kfile = out.parent / "K" / f"cert_l{level}_{method}.npy"
            machine_before = provenance()["machine"]
            row = {"level": level, "method": method, "current": run(here, level, args.re, method, args.lam, kfile)}
            if args.baseline_tree:
                kb = out.parent / "K" / f"cert_l{level}_{method}_baseline.npy"
                row["baseline"] = run(args.baseline_tree.resolve(), level, args.re, method, args.lam, kb)
                K, Kb = np.load(kfile), np.load(kb)
                row["K_distance"] = float(np.linalg.norm(K - Kb) / np.linalg.norm(Kb))
            row["machine_before"], row["machine_after"] = machine_before, provenance()["machine"]
            rows.append(row)
            c, b = row["current"], row.get("baseline")
            cert = c["phases"].get("certificate", 0.0)
            lines.append(
                f"| {level} | {method} | {c['seconds']:.1f} | {cert:.2f} | {cert / c['seconds']:.0%} | "
                f"{c['phases'].get('closed_loop', 0.0):.2f} | {c['phases'].get('initial_feedback', 0.0):.2f} | "
                + (f"{b['seconds']:.1f} | {c['seconds'] / b['seconds']:.2f} | {row['K_distance']:.1e} | " if b else
                   "- | - | - | ")
                + f"{c['certified']:.1e} | {c['residual']:.1e} |")
            print(lines[-1], flush=True)
    meta = provenance()
    out.with_suffix(".json").write_text(json.dumps({"provenance": meta, "rows": rows}, indent=1))
    out.with_suffix(".md").write_text(f"Commit {meta['commit']}, {meta['date']}, Re {args.re:g}, λ {args.lam:g}; "
                                      f"machine before each pair in the JSON\n\n" + "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
