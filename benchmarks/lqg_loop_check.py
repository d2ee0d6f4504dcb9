"""The cylinder's LQG loops: the sparse loop search against dense eigenvalues of the projected level-0 model.

    python benchmarks/lqg_loop_check.py [--level 0] [--re 100] [--orders 22 32] [--out out/benchmarks/lqg_loop_check]

Builds the DFG cylinder, solves ``lqr(lam=1)`` and ``lqe(rv=1e-2)`` (the demo's design), and for
the full-order compensator and the reduced ones of ``--orders`` computes the finite spectrum of the
linear loop with the plant twice: by :func:`descriptorlqr.compensator.loop.loop_spectrum` (the
sparse searches through SMW solves; the loop has ``2 n_v`` velocities) and densely on the projected
model (the full-order loop by the separation principle, ``eig(Â − B̂K̂) ∪ eig(Â − L̂Ĉ)``, the reduced
ones as the block matrix ``[[Â, B̂ Cr], [Br Ĉ, Ar]]``, both of the projected plant's ``n_v − n_p``
states).  Reports, per loop, the ten rightmost eigenvalues of each and the largest distance of a
searched eigenvalue from the dense set, with the seconds of each; writes ``<out>.json`` and
``<out>.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from descriptorlqr.compensator.loop import loop_spectrum
from descriptorlqr.flows.cylinder import cylinder
from descriptorlqr.linalg.threads import openblas_all_threads
from descriptorlqr.output_feedback import design_lqg

#: Eigenvalues compared per loop.
COMPARED = 10


def rightmost(lam: np.ndarray, count: int = COMPARED) -> np.ndarray:
    """The ``count`` eigenvalues of largest real part, by decreasing real part."""
    lam = np.asarray(lam, dtype=complex)
    return lam[np.lexsort((-lam.imag, -lam.real))][:count]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--level", type=int, default=0)
    parser.add_argument("--re", type=float, default=100.0)
    parser.add_argument("--orders", type=int, nargs="+", default=[22, 32])
    parser.add_argument("--out", default="out/benchmarks/lqg_loop_check")
    args = parser.parse_args()

    model = cylinder(level=args.level, Re=args.re)
    sys = model.sys
    regulator = sys.lqr(lam=1.0, factor=True)
    full, reduced = design_lqg(model, regulator, error_bounds=(), orders=args.orders)
    t0 = time.perf_counter()
    with openblas_all_threads():
        p = sys.projected(max_states=sys.nstates)
        Kh, Lh = full.K @ p.T, p.T.T @ full.L
        dense = {"full": np.concatenate([sla.eigvals(p.A - p.B @ Kh), sla.eigvals(p.A - Lh @ p.C)])}
    seconds = {"full": time.perf_counter() - t0}
    comps = {"full": full, **{f"order {r}": (c.result if hasattr(c, "result") else c) for r, c in reduced.items()}}
    for label, comp in comps.items():
        if label == "full":
            continue
        t0 = time.perf_counter()
        with openblas_all_threads():
            loop = np.block([[p.A, p.B @ comp.Cr], [comp.Br @ p.C, comp.Ar]])
            dense[label] = sla.eigvals(loop)
        seconds[label] = time.perf_counter() - t0
    rows = []
    for label, comp in comps.items():
        t0 = time.perf_counter()
        spec = loop_spectrum(sys, comp)
        t_search = time.perf_counter() - t0
        found, ref = rightmost(spec.eigenvalues), rightmost(dense[label])
        distance = max(float(np.abs(dense[label] - z).min() / max(1.0, abs(z))) for z in found)
        rows.append({"loop": label, "states": int(p.A.shape[0] + comp.order), "search_seconds": t_search,
                     "dense_seconds": seconds[label], "distance": distance,
                     "same_rightmost": bool(abs(found[0] - ref[0]) <= 1e-6 * max(1.0, abs(ref[0]))),
                     "searched": [[z.real, z.imag] for z in found], "dense": [[z.real, z.imag] for z in ref]})
        print(f"{label}: search {t_search:.1f} s, dense {seconds[label]:.1f} s, rightmost searched {found[0]:.4f} "
              f"dense {ref[0]:.4f}, largest distance of a searched eigenvalue from the dense set {distance:.1e}",
              flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"level": args.level, "Re": args.re, "rows": rows}, indent=2))
    lines = ["| loop | states | search [s] | dense [s] | rightmost (search) | rightmost (dense) | distance |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        s, d = complex(*r["searched"][0]), complex(*r["dense"][0])
        lines.append(f"| {r['loop']} | {r['states']} | {r['search_seconds']:.1f} | {r['dense_seconds']:.1f} | "
                     f"{s.real:+.4f} {s.imag:+.4f}i | {d.real:+.4f} {d.imag:+.4f}i | {r['distance']:.1e} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
