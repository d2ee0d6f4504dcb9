"""Same results before and after a refactoring: K and the step counts of the default LQR runs.

Solves ``lqr(lam=1)`` with ``method='radi'`` and ``method='newton-adi'`` (their defaults
otherwise) on the vortex street, levels 0 and 1 at Re 300 and 500, and writes each K with its
step counts, shifts and certified residual to one ``.npz`` file.  With ``--compare`` it reads a
file written before and reports, per run, the relative difference of K and whether the step
counts are the same; the exit status is 1 when any K differs by more than ``--rtol`` or any
count differs.

    python benchmarks/same_results.py --save out/same_results/before.npz
    python benchmarks/same_results.py --save out/same_results/after.npz --compare out/same_results/before.npz
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import descriptorlqr as dl

CASES = [(level, Re, method) for level in (0, 1) for Re in (300, 500) for method in ("radi", "newton-adi")]


def _counts(history) -> dict:
    """The step counts of a run: Newton steps with their ADI steps, or RADI's steps."""
    return {"steps": len(history.steps), "adi_steps": [int(s["adi_steps"]) for s in history.steps],
            "shifts": int(np.size(history.shifts)), "factorizations": int(history.solver.get("factorizations", -1))}


def run(cases) -> dict:
    out, models = {}, {}
    for level, Re, method in cases:
        if (level, Re) not in models:
            models[(level, Re)] = dl.von_karman(level=level, Re=Re)
        res = models[(level, Re)].sys.lqr(lam=1.0, method=method)
        key = f"L{level}_Re{Re}_{method}"
        out[key] = {"K": res.K, "counts": _counts(res.history), "certified": res.history.certified_residual}
        print(f"{key}: {out[key]['counts']['steps']} steps, ADI {out[key]['counts']['adi_steps']}, "
              f"certified {res.history.certified_residual:.3e}", flush=True)
    return out


def save(path: Path, results: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f"{k}__K": v["K"] for k, v in results.items()}
    meta = {k: {"counts": v["counts"], "certified": v["certified"]} for k, v in results.items()}
    np.savez(path, meta=json.dumps(meta), **arrays)


def compare(results: dict, reference: Path, rtol: float) -> bool:
    with np.load(reference) as f:
        meta = json.loads(str(f["meta"]))
        same = True
        for key, now in results.items():
            K0 = f[f"{key}__K"]
            diff = float(np.linalg.norm(now["K"] - K0) / np.linalg.norm(K0))
            counts_equal = now["counts"] == meta[key]["counts"]
            ok = diff <= rtol and counts_equal
            same &= ok
            detail = "" if counts_equal else f" (before {meta[key]['counts']}, now {now['counts']})"
            print(f"{key:28s} rel. K difference {diff:.2e}  counts {'same' if counts_equal else 'DIFFERENT'}"
                  f"{detail}  {'ok' if ok else 'CHANGED'}")
    return same


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--save", type=Path, required=True, help="where to write this run's K and counts (.npz)")
    parser.add_argument("--compare", type=Path, help="a file written before, to compare with")
    parser.add_argument("--rtol", type=float, default=1e-12, help="largest relative K difference accepted")
    args = parser.parse_args()
    results = run(CASES)
    save(args.save, results)
    if args.compare is not None and not compare(results, args.compare, args.rtol):
        sys.exit(1)


if __name__ == "__main__":
    main()
