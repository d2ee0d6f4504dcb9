"""Time ``import descriptorlqr`` in fresh interpreters, beside ``import numpy, scipy.sparse`` (the floor).

    python benchmarks/import_time.py --repeats 5

Writes ``out/benchmarks/import_time.json``: the median and all runs of each, with the
machine-speed figures of :func:`lqr_levels.machine_speed` (run nothing else meanwhile).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from lqr_levels import provenance  # noqa: E402

STATEMENTS = {
    "numpy + scipy.sparse (floor)": "import numpy, scipy.sparse",
    "descriptorlqr": "import descriptorlqr",
    "the solvers: from descriptorlqr import lqr": "from descriptorlqr import lqr",
    "the flow model: from descriptorlqr import von_karman": "from descriptorlqr import von_karman",
    "descriptorlqr + control": "import descriptorlqr, control",
}


def seconds(statement: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", statement], check=True)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default="out/benchmarks/import_time.json")
    args = ap.parse_args(argv)
    seconds("import descriptorlqr, control")  # warm the file cache
    rows = {}
    for name, statement in STATEMENTS.items():
        runs = [seconds(statement) for _ in range(args.repeats)]
        rows[name] = {"median": statistics.median(runs), "runs": runs}
        print(f"{name:52s} median {rows[name]['median']:.2f} s  runs {[round(r, 2) for r in runs]}", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows, **provenance()}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
