"""The synthetic test family through every method, against a dense CARE: the table of issue 14.

For each system of :func:`descriptorlqr.synthetic.family` (and an unstabilisable one, which
must raise) and each method (``newton-adi``,
``radi``, ``auto``) it records ‖K − K_dense‖/‖K_dense‖ (SciPy's CARE on the projected model),
the certified residual beside the iteration's own, the time, and what was raised.  With
``--baseline-tree`` the same systems (written as ``.npz``) also go through another checkout of
the package in a subprocess — say the commit before the certificates — and its rows show what
that code reported (its "residual" is its recurrence) and what its factor's residual really was.

    python benchmarks/trust_family.py --baseline-tree ../baseline

Writes ``out/benchmarks/trust_family.json`` and ``.md``.
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np
import scipy.linalg as sla

sys.path.insert(0, str(Path(__file__).parent))
from baseline_tree import comparison_arguments, run_in_tree, write_results  # noqa: E402

METHODS = ("newton-adi", "radi", "auto")

#: Run in the baseline checkout: ``python -c BASELINE_SCRIPT npz method lam`` prints one JSON row.
BASELINE_SCRIPT = r"""
path, method, lam = sys.argv[1], sys.argv[2], float(sys.argv[3])
s = load_npz(path)
row = {}
t0 = time.perf_counter()
try:
    kw = {} if method == "auto" else {"method": method}
    res = s.lqr(lam=lam, on_failure="warn", **kw)
    row.update(ok=True, converged=bool(res.history.converged), reported=float(res.history.final_residual),
               K=res.K.tolist(), Z=None if res.S is None else res.S.Z.tolist())
except Exception as exc:
    row.update(ok=False, error=f"{type(exc).__name__}: {' '.join(str(exc).split())[:160]}")
row["seconds"] = time.perf_counter() - t0
print(json.dumps(row))
"""


def dense_reference(sys_, lam):
    p = sys_.projected()
    X = sla.solve_continuous_are(p.A, p.B, lam * p.C.T @ p.C, np.eye(sys_.ninputs))
    return (p.B.T @ X) @ (sys_.M @ p.T).T


def _relative_error(K, Kd) -> float:
    """‖K − K_dense‖/‖K_dense‖, NaN where there is no dense K (an unstabilisable system)."""
    return float("nan") if Kd is None else float(np.linalg.norm(K - Kd) / np.linalg.norm(Kd))


def true_residual(sys_, Z, lam) -> float:
    """Residual of ``X = Z Zᵀ`` on the projected model, in extended precision (the reference)."""
    p = sys_.projected()
    L = np.longdouble
    Zh = (p.T.T @ (sys_.M @ Z)).astype(L)
    A, B, C = p.A.astype(L), p.B.astype(L), p.C.astype(L)
    X = Zh @ Zh.T
    R = lam * C.T @ C + A.T @ X + X @ A - (X @ B) @ (B.T @ X)
    return float(np.linalg.norm(R.astype(float), 2) / np.linalg.norm(lam * (p.C.T @ p.C), 2))


def run_current(sys_, lam, method, Kd) -> dict:
    t0 = time.perf_counter()
    row = {}
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res = sys_.lqr(lam=lam, method=method, on_failure="warn")
        h = res.history
        row.update(ok=True, chosen=h.method, converged=bool(h.converged), reported=h.final_residual,
                   certified=h.certified_residual, floor=h.certificate["floor"],
                   K_error=_relative_error(res.K, Kd),
                   true=true_residual(sys_, res.S.Z, lam), max_real=float(res.E.real.max()),
                   warnings=[str(w.message)[:100] for w in caught])
    except Exception as exc:  # noqa: BLE001 - a row says what was raised
        row.update(ok=False, error=f"{type(exc).__name__}: {' '.join(str(exc).split())[:160]}")
    row["seconds"] = time.perf_counter() - t0
    return row


def run_baseline(tree: Path, npz: Path, sys_, lam, method, Kd) -> dict:
    row = run_in_tree(tree, BASELINE_SCRIPT, str(npz), method, str(lam))
    if row.get("ok"):
        K = np.array(row.pop("K"))
        Z = row.pop("Z")
        row["K_error"] = _relative_error(K, Kd)
        row["true"] = true_residual(sys_, np.array(Z), lam) if Z is not None else float("nan")
    return row


def markdown(rows: list[dict], baseline: bool) -> str:
    head = ("| case | n | unstable | method | chose | converged | ‖K−K_dense‖/‖K_dense‖ | certified | iteration | "
            "true residual | floor | time [s] |")
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        c = r["current"]
        if c["ok"]:
            lines.append(f"| {r['case']} | {r['n']} | {r['unstable']} | {r['method']} | {c['chosen']} | "
                         f"{'yes' if c['converged'] else 'no'} | {c['K_error']:.1e} | {c['certified']:.1e} | "
                         f"{c['reported']:.1e} | {c['true']:.1e} | {c['floor']:.0e} | {c['seconds']:.2f} |")
        else:
            lines.append(f"| {r['case']} | {r['n']} | {r['unstable']} | {r['method']} | | raised | "
                         f"{c['error']} | | | | | {c['seconds']:.2f} |")
    if baseline:
        lines += ["", "The same systems through the baseline checkout (its residual is its recurrence):", "",
                  "| case | method | reported converged | reported residual | true residual | ‖K−K_dense‖/‖K_dense‖ | "
                  "time [s] |", "|" + "---|" * 7]
        for r in rows:
            b = r["baseline"]
            if b.get("ok"):
                lines.append(f"| {r['case']} | {r['method']} | {'yes' if b['converged'] else 'no'} | "
                             f"{b['reported']:.1e} | {b['true']:.1e} | {b['K_error']:.1e} | {b['seconds']:.2f} |")
            else:
                lines.append(f"| {r['case']} | {r['method']} | raised | {b['error']} | | | |")
    return "\n".join(lines)


def main() -> int:
    from descriptorlqr import synthetic
    from descriptorlqr.io import save_npz
    from descriptorlqr.spectrum import unstable_eigenpairs

    args = comparison_arguments(__doc__, "out/benchmarks/trust_family")
    out = args.out
    rows = []
    cases = {**synthetic.family(), "ode-unstabilisable": (synthetic.unstabilizable_ode(), 1.0)}
    for name, (sys_, lam) in cases.items():
        Kd = None if name == "ode-unstabilisable" else dense_reference(sys_, lam)
        npz = save_npz(sys_, out.parent / "family" / name)
        unstable = int(unstable_eigenpairs(sys_)[0].size)
        for method in METHODS:
            row = {"case": name, "n": sys_.nstates, "unstable": unstable, "method": method, "lam": lam,
                   "current": run_current(sys_, lam, method, Kd)}
            if args.baseline_tree:
                row["baseline"] = run_baseline(args.baseline_tree.resolve(), npz.resolve(), sys_, lam, method, Kd)
            rows.append(row)
            c = row["current"]
            print(f"{name:22s} {method:10s} " + (f"K {c['K_error']:.1e} certified {c['certified']:.1e}" if c["ok"]
                                                 else c["error"]), flush=True)
    write_results(out, rows, markdown(rows, args.baseline_tree is not None))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
