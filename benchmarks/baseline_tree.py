"""Run a snippet in another checkout of the package: a subprocess with that tree first on the path.

The benchmarks that compare with a baseline (``trust_family.py``, ``hard_systems.py``) write
their systems as ``.npz`` and run the same call there; the snippet prints one JSON row.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

#: The first lines of every snippet: imports, and warnings silenced (the row says what went wrong).
SNIPPET_HEAD = r"""
import json, sys, time, warnings
import numpy as np
from descriptorlqr.io import load_npz
warnings.simplefilter("ignore")
"""


def run_in_tree(tree: Path, snippet: str, *args: str) -> dict:
    """The JSON row that ``snippet`` prints last when run with ``args`` in ``tree``, or ``{ok: False, error}``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.run([sys.executable, "-c", SNIPPET_HEAD + snippet, *args], capture_output=True, text=True,
                          env=env, cwd=tree)
    if proc.returncode != 0:
        return {"ok": False, "error": proc.stderr.strip().splitlines()[-1][:140] if proc.stderr else "crashed"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def comparison_arguments(doc: str, out: str) -> argparse.Namespace:
    """``--baseline-tree`` and ``--out`` (whose folder is made) of a benchmark that compares with a checkout."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline-tree", type=Path, help="another checkout of the package to run the same cases")
    ap.add_argument("--out", default=out)
    args = ap.parse_args()
    args.out = Path(args.out)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    return args


def write_results(out: Path, rows: list, text: str) -> None:
    """``out.json`` (rows and provenance) and ``out.md`` (the table under its provenance); the table printed."""
    from lqr_levels import provenance

    meta = provenance()
    out.with_suffix(".json").write_text(json.dumps({"provenance": meta, "rows": rows}, indent=1, default=float))
    out.with_suffix(".md").write_text(f"Commit {meta['commit']}, {meta['date']}, machine {meta['machine']}\n\n"
                                      + text + "\n")
    print(text)
