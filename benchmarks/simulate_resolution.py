"""Does ``simulate`` say when dt does not resolve the flow?  Its steps-per-period estimate against the answer.

    python benchmarks/simulate_resolution.py [--level 0] [--re 300] [--T 40] [--dts 0.005 0.01 0.02 ...]

The uncontrolled vortex street from the default perturbation, one run per ``dt`` (semi-implicit
BDF2): the decay rate and shedding frequency the command line reports, the RMS amplitude of the
last quarter, their errors against the smallest ``dt``, and ``meta['steps_per_period']`` /
``meta['local_error']`` with whether the run warned.  Results: ``out/benchmarks/simulate_resolution.json``.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

import descriptorlqr as dl
from descriptorlqr.closed_loop import decay_rate, shedding_frequency
from descriptorlqr.flows.simulate import simulate

OUT = Path("out/benchmarks")


def _amplitude(run) -> float:
    tail = run.t >= 0.75 * run.t[-1]
    y = run.y[tail]
    return float(np.sqrt(np.mean((y - y.mean(axis=0)) ** 2)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--level", type=int, default=0)
    parser.add_argument("--re", type=float, default=300.0)
    parser.add_argument("--T", type=float, default=40.0)
    parser.add_argument("--dts", type=float, nargs="+", default=[0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.25])
    args = parser.parse_args()
    model = dl.von_karman(level=args.level, Re=args.re)
    rows = []
    for dt in sorted(args.dts):
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            run = simulate(model, T=args.T, dt=dt, progress=False)
        warned = [str(w.message)[:60] for w in caught if "resolve" in str(w.message)]
        rows.append({"dt": dt, "decay_rate": decay_rate(run), "frequency": shedding_frequency(run),
                     "amplitude": _amplitude(run), "steps_per_period": run.meta["steps_per_period"],
                     "local_error": run.meta["local_error"], "warned": bool(warned),
                     "seconds": time.perf_counter() - t0})
        print(rows[-1], flush=True)
    ref = rows[0]
    print(f"\n{model.summary()}, T = {args.T:g}; errors against dt = {ref['dt']:g}\n")
    print("| dt | steps/period (estimate) | local error | warns | decay rate | frequency | frequency error "
          "| amplitude error |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        warns = 'yes' if r['warned'] else 'no'
        print(f"| {r['dt']:g} | {r['steps_per_period']:.1f} | {r['local_error']:.2g} | {warns} "
              f"| {r['decay_rate']:+.3f} | {r['frequency']:.3f} | {r['frequency'] / ref['frequency'] - 1:+.1%} "
              f"| {r['amplitude'] / ref['amplitude'] - 1:+.1%} |")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "simulate_resolution.json").write_text(json.dumps({"level": args.level, "Re": args.re, "T": args.T,
                                                              "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
