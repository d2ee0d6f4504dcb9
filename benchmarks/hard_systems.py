"""The hard family (``descriptorlqr.hard_systems``) through every method, against dense references.

For each member and method (``dense``, ``radi``, ``newton-adi``) a row records
‖K − K_ref‖/‖K_ref‖, the certified residual and its target, the backward error, the
forward-error estimate of ``X`` (``history.conditioning``), the time, or the first line of the
error raised.  With ``--baseline-tree`` the same systems (written as ``.npz`` with their weights)
also go through another checkout in a subprocess, and the table shows its outcome beside.

    python benchmarks/hard_systems.py --baseline-tree ../baseline

Writes ``out/benchmarks/hard_systems.json`` and ``.md``.
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from baseline_tree import comparison_arguments, run_in_tree, write_results  # noqa: E402

METHODS = ("dense", "radi", "newton-adi")

#: Run in the baseline checkout: ``python -c BASELINE_SCRIPT npz method`` prints one JSON row.
BASELINE_SCRIPT = r"""
path, method = sys.argv[1], sys.argv[2]
s = load_npz(path)
weights = np.load(path)
row = {}
t0 = time.perf_counter()
try:
    try:
        res = s.lqr(Qy=weights["Qy"], R=weights["R"], method=method)
    except TypeError as exc:  # a baseline from before Qy (its positional Q was the output weight)
        if "Qy" not in str(exc):
            raise
        res = s.lqr(weights["Qy"], weights["R"], method=method)
    row.update(ok=True, certified=float(res.history.certified_residual), K=res.K.tolist())
except Exception as exc:
    row.update(ok=False, error=f"{type(exc).__name__}: {' '.join(str(exc).split())[:140]}")
row["seconds"] = time.perf_counter() - t0
print(json.dumps(row))
"""


def _first_line(exc: Exception) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split())[:140]}"


def run_current(case, method: str, Kd: np.ndarray) -> dict:
    import descriptorlqr as dl

    t0 = time.perf_counter()
    row = {}
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res = dl.lqr(case.sys, Qy=case.Qy, R=case.R, method=method)
        h = res.history
        row.update(ok=True, K_error=float(np.linalg.norm(res.K - Kd) / np.linalg.norm(Kd)),
                   certified=h.certified_residual, target=h.certificate["target"],
                   backward=h.certificate["backward_error"], x_error=h.conditioning["x_error"],
                   warned=any("ill-conditioned" in str(w.message) for w in caught))
    except Exception as exc:  # noqa: BLE001 - a row says what was raised
        row.update(ok=False, error=_first_line(exc))
    row["seconds"] = time.perf_counter() - t0
    return row


def run_baseline(tree: Path, npz: Path, method: str, Kd: np.ndarray) -> dict:
    row = run_in_tree(tree, BASELINE_SCRIPT, str(npz), method)
    if row.get("ok"):
        row["K_error"] = float(np.linalg.norm(np.array(row.pop("K")) - Kd) / np.linalg.norm(Kd))
    return row


def _cell(row: dict) -> str:
    if not row.get("ok"):
        return row["error"].split(":")[0] + ": " + row["error"].split(":", 1)[1][:70].strip()
    return f"K {row['K_error']:.0e}"


def markdown(rows: list[dict], baseline: bool) -> str:
    head = "| system | method | ‖K−K_ref‖/‖K_ref‖ | certified (target) | backward error | X error estimate | time [s] |"
    if baseline:
        head += " before |"
    lines = [head, "|" + "---|" * (8 if baseline else 7)]
    for r in rows:
        c = r["current"]
        if c["ok"]:
            warn = " (warns)" if c["warned"] else ""
            line = (f"| {r['case']} | {r['method']} | {c['K_error']:.1e} | {c['certified']:.1e} ({c['target']:.0e}) | "
                    f"{c['backward']:.0e} | {c['x_error']:.0e}{warn} | {c['seconds']:.2f} |")
        else:
            line = f"| {r['case']} | {r['method']} | {c['error']} | | | | {c['seconds']:.2f} |"
        if baseline:
            line += f" {_cell(r['baseline'])} |"
        lines.append(line)
    return "\n".join(lines)


def main() -> int:
    from descriptorlqr.hard_systems import hard_family
    from descriptorlqr.io import save_npz

    args = comparison_arguments(__doc__, "out/benchmarks/hard_systems")
    out = args.out
    rows = []
    for name, case in hard_family().items():
        Kd = case.reference()
        npz = save_npz(case.sys, out.parent / "hard" / name, Qy=case.Qy, R=case.R)
        for method in METHODS:
            row = {"case": name, "n": case.sys.nstates, "method": method, "current": run_current(case, method, Kd)}
            if args.baseline_tree:
                row["baseline"] = run_baseline(args.baseline_tree.resolve(), npz.resolve(), method, Kd)
            rows.append(row)
            print(f"{name:24s} {method:10s} {_cell(row['current'])}"
                  + (f"   before: {_cell(row['baseline'])}" if args.baseline_tree else ""), flush=True)
    write_results(out, rows, markdown(rows, args.baseline_tree is not None))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
