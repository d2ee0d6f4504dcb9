"""Does MKL's OpenMP wait policy matter for the solves?  Three settings, alternated, one command.

``package`` is the package as it is (it sets no OpenMP variable: MKL's threads spin for their
default 200 ms after each call); ``environment`` sets ``OMP_WAIT_POLICY=PASSIVE`` before anything
is imported (what the package did at import until 2026-12); ``scoped`` sets the Intel OpenMP
blocktime to 0 around each PARDISO call only, by ``kmp_set_blocktime``.  Each run is a fresh
interpreter doing a RADI ``lqr`` on one level; the settings are alternated ``--repeat`` times so
that drift of the machine's speed (recorded before and after) hits all of them alike.

    python benchmarks/openmp_wait.py --level 1 --repeat 2

Writes ``out/benchmarks/openmp_wait.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from lqr_levels import machine_speed, provenance  # noqa: E402

#: One run: ``python -c RUN setting level`` prints a JSON row.
RUN = r"""
import ctypes, json, os, sys, time
setting, level = sys.argv[1], int(sys.argv[2])
import descriptorlqr as dl
from descriptorlqr.linalg import pardiso
if setting == "scoped":
    plain_call = pardiso.PardisoAnalysis.call

    def call(self, *args, **kwargs):
        try:  # loaded by MKL at its first call: looked up, never loaded here
            omp = ctypes.CDLL("libiomp5.so", mode=os.RTLD_NOLOAD)
        except OSError:
            return plain_call(self, *args, **kwargs)
        before = omp.kmp_get_blocktime()
        omp.kmp_set_blocktime(0)
        try:
            return plain_call(self, *args, **kwargs)
        finally:
            omp.kmp_set_blocktime(before)

    pardiso.PardisoAnalysis.call = call
sys_ = dl.von_karman(level=level, Re=500.0).sys
t0 = time.perf_counter()
res = sys_.lqr(lam=1.0, method="radi")
h = res.history
print(json.dumps({"setting": setting, "lqr_seconds": time.perf_counter() - t0, "radi_seconds": h.timings["radi"],
                  "solve_seconds": h.solver["solve_seconds"], "solved_columns": h.solver["solved_columns"],
                  "certified_residual": h.certified_residual}))
"""

SETTINGS = ("package", "environment", "scoped")


def run(setting: str, level: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if setting == "environment":
        env["OMP_WAIT_POLICY"] = "PASSIVE"
    out = subprocess.run([sys.executable, "-c", RUN, setting, str(level)], env=env, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--level", type=int, default=1)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("out/benchmarks/openmp_wait.json"))
    args = parser.parse_args(argv)
    report = {"provenance": provenance(), "level": args.level, "rows": []}
    for _ in range(args.repeat):
        for setting in SETTINGS:
            row = run(setting, args.level)
            print(json.dumps(row), flush=True)
            report["rows"].append(row)
    report["machine_after"] = machine_speed()
    for setting in SETTINGS:
        times = [r["lqr_seconds"] for r in report["rows"] if r["setting"] == setting]
        print(f"{setting:12s} lqr {' / '.join(f'{t:.1f}' for t in times)} s")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
