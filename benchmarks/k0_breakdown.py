"""Where the solves of ``K0`` and of the closed-loop check go, search by search (issue 19, item 2).

``history.profile`` gives one row for the whole ``initial_feedback`` phase; this script runs the
default ``lqr(lam=1, tol=1e-10)`` on saved models (``benchmarks/floor.py`` builds them) with the
searches of :mod:`descriptorlqr.spectrum` wrapped, and writes one row per search: which (shift-
and-invert at ``σ``, the rightmost-eigenvalue detector, the polish), with or without a feedback,
its solve calls, its seconds and, for the shift-and-invert searches, the radius of the disc it
searched (the distance from ``σ`` of the farthest eigenvalue found; for the one rational Krylov
space of all shifts, the largest of them) and the unstable eigenvalues in it.

    python benchmarks/k0_breakdown.py --levels 1 4 --re 500

Results: ``out/benchmarks/k0_breakdown.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from floor import _model_path, ensure_model  # noqa: E402
from lqr_levels import provenance  # noqa: E402


def instrumented_run(level: int, Re: float) -> dict:
    """The default LQR on the saved model with every search of ``spectrum`` recorded."""
    from descriptorlqr import spectrum
    from descriptorlqr.equations import bernoulli as bernoulli_module
    from descriptorlqr.io import load_npz

    system = load_npz(_model_path(level, Re))
    rows, phase = [], ["K0"]

    def calls():
        return system.operator.stats.as_dict()["solve_calls"]

    def wrap(name):
        real = getattr(spectrum, name)

        def recorded(*args, **kwargs):
            c0, t0 = calls(), time.perf_counter()
            out = real(*args, **kwargs)
            row = {"phase": phase[0], "search": name, "solve_calls": calls() - c0,
                   "seconds": time.perf_counter() - t0,
                   "feedback": name != "polish_unstable" and (kwargs.get("K") is not None
                                                               or (len(args) > 1 and args[1] is not None))}
            if name == "finite_eigs":
                sigma = complex(kwargs.get("sigma", 0.0))
                lam = out[0] if isinstance(out, tuple) else out
                row.update(sigma=[sigma.real, sigma.imag], k=kwargs.get("k"),
                           radius=float(np.abs(lam - sigma).max()) if lam.size else 0.0,
                           unstable=[[z.real, z.imag] for z in lam[lam.real > 0]])
            if name == "rational_search":
                settled = [f for f in out.found if f is not None]
                row.update(shifts=[[complex(f[0]).real, complex(f[0]).imag] for f in settled],
                           dimension=out.dimension, unsettled=len(out.unsettled),
                           radius=max((float(np.abs(f[1] - f[0]).max()) for f in settled if f[1].size), default=0.0),
                           unstable=[[z.real, z.imag] for f in settled for z in f[1][f[1].real > 0]])
            rows.append(row)
            return out

        setattr(spectrum, name, recorded)
        if hasattr(bernoulli_module, name):
            setattr(bernoulli_module, name, recorded)

    for name in ("rational_search", "finite_eigs", "rightmost_search", "polish_unstable"):
        wrap(name)
    real_closed = spectrum.closed_loop_spectrum

    def closed(*args, **kwargs):
        phase[0] = "closed-loop check"
        return real_closed(*args, **kwargs)

    import descriptorlqr.equations.certify as certify_module
    import descriptorlqr.equations.radi as radi_module
    certify_module.closed_loop_spectrum = closed
    real_setup = radi_module.shift_setup

    def setup(*args, **kwargs):
        phase[0] = "shifts"
        return real_setup(*args, **kwargs)

    radi_module.shift_setup = setup
    t0 = time.perf_counter()
    res = system.lqr(lam=1.0, tol=1e-10, progress=False)
    h = res.history
    return {"level": level, "Re": Re, "n_v": system.n_v, "lqr_seconds": time.perf_counter() - t0,
            "unstable": [[z.real, z.imag] for z in h.open_loop_unstable], "rows": rows,
            "profile": {k: v for k, v in h.profile.items() if k in ("initial_feedback", "closed_loop")}}


def markdown(record: dict) -> str:
    lines = [f"machine: {record['machine']}", ""]
    for run in record["runs"]:
        lines += [f"#### level {run['level']}, Re {run['Re']:g} (n_v {run['n_v']}), LQR {run['lqr_seconds']:.1f} s", "",
                  "| phase | search | σ | feedback | solve calls | seconds | disc radius | unstable found |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in run["rows"]:
            sigma = complex(*r["sigma"]) if "sigma" in r else None
            where = (f"{len(r['shifts'])} shifts, dimension {r['dimension']}, {r['unsettled']} unsettled"
                     if "shifts" in r else "" if sigma is None else f"{sigma:.3g}")
            lines.append(f"| {r['phase']} | {r['search']} | {where} | "
                         f"{'K' if r['feedback'] else ''} | {r['solve_calls']} | {r['seconds']:.2f} | "
                         f"{r.get('radius', float('nan')):.3f} | {len(r.get('unstable', []))} |")
        for phase, p in run["profile"].items():
            lines.append(f"\n{phase}: {p['seconds']:.2f} s, {p['solve_calls']} solve calls ({p['solve_seconds']:.2f} "
                         f"s), {p['factorizations']} factorisations ({p['factor_seconds']:.2f} s)")
        lines.append("")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[1])
    ap.add_argument("--re", type=float, nargs="+", default=[500.0])
    ap.add_argument("--out", default=str(ROOT / "out" / "benchmarks" / "k0_breakdown"))
    args = ap.parse_args()
    record = {**provenance(), "argv": sys.argv[1:], "runs": []}
    for level in args.levels:
        for Re in args.re:
            ensure_model(level, Re)
            record["runs"].append(instrumented_run(level, Re))
            print(markdown({"machine": record["machine"], "runs": record["runs"][-1:]}), flush=True)
    Path(args.out + ".json").write_text(json.dumps(record, indent=1, default=str))
    Path(args.out + ".md").write_text(markdown(record))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
