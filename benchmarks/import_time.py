"""Time ``import descriptorlqr`` in fresh interpreters, beside ``import numpy, scipy.sparse`` (the floor).

    python benchmarks/import_time.py --repeats 5 [--baseline-tree ../baseline]

Writes ``out/benchmarks/import_time.json``: the median and all runs of each, with the
machine-speed figures of :func:`lqr_levels.machine_speed` (run nothing else meanwhile).  With
``--baseline-tree`` (another checkout) each statement runs there too, alternating with this
tree, and the ratio of the medians is reported.
"""

from __future__ import annotations

import argparse
import json
import os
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
    "the exceptions: from descriptorlqr import ControlArgument": "from descriptorlqr import ControlArgument",
    "the solvers: from descriptorlqr import lqr": "from descriptorlqr import lqr",
    "the flow model: from descriptorlqr import von_karman": "from descriptorlqr import von_karman",
    "descriptorlqr + control": "import descriptorlqr, control",
}


def seconds(statement: str, tree: Path | None = None) -> float:
    env = None if tree is None else {**os.environ, "PYTHONPATH": str(tree)}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", statement], check=True, env=env, cwd=tree)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default="out/benchmarks/import_time.json")
    ap.add_argument("--baseline-tree", type=Path, help="another checkout to time the same statements in")
    args = ap.parse_args(argv)
    seconds("import descriptorlqr, control")  # warm the file cache
    rows = {}
    for name, statement in STATEMENTS.items():
        runs, base = [], []
        for _ in range(args.repeats):
            runs.append(seconds(statement))
            if args.baseline_tree is not None:
                base.append(seconds(statement, args.baseline_tree))
        rows[name] = {"median": statistics.median(runs), "runs": runs}
        line = f"{name:60s} median {rows[name]['median']:.3f} s"
        if base:
            rows[name].update(baseline_median=statistics.median(base), baseline_runs=base,
                              ratio=statistics.median(runs) / statistics.median(base))
            line += f"  baseline {rows[name]['baseline_median']:.3f} s  ratio {rows[name]['ratio']:.2f}"
        print(line, flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows, **provenance()}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
