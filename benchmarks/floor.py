"""The default LQR against a baseline commit, per phase, in one command (issue 19).

Each row (level, Re) solves ``sys.lqr(lam=1, tol=1e-10)`` with the default method on the same
saved model, once with the code of ``--baseline`` (a git worktree under ``out/baseline/``) and
once with this checkout, each in a fresh process, alternating which goes first between repeats
(the VM's speed drifts).  The machine-speed figures are measured before every pair.  A row keeps
the wall time of the LQR, its phases (``history.profile`` where the code has it: solves,
factorisations and the rest per phase), the RADI or ADI steps, the shifts, the certified residual,
the peak RSS and ``‖K − K_baseline‖ / ‖K_baseline‖``.  The floor of a run is its solve and
factorisation time (:func:`descriptorlqr.equations.profile.profile_floor`).

    python benchmarks/floor.py --levels 1 2 --re 100 300 500 --baseline b136940
    python benchmarks/floor.py --levels 4 --re 500 --baseline b136940 --repeats 1

Results: ``out/benchmarks/floor.json`` and ``floor.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "out" / "benchmarks" / "floor"


def _model_path(level: int, Re: float) -> Path:
    return OUT / f"model_L{level}_re{Re:g}.npz"


def ensure_model(level: int, Re: float) -> dict:
    """Build and save the model unless its file exists; its size either way."""
    path = _model_path(level, Re)
    if not path.exists():
        from descriptorlqr import von_karman
        from descriptorlqr.io import save_npz

        print(f"building level {level}, Re {Re:g} ...", flush=True)
        save_npz(von_karman(level=level, Re=Re).sys, path)
    with np.load(path) as f:
        return {"n_v": int(f["M_shape"][0]), "file": str(path)}


def baseline_tree(ref: str) -> Path:
    """A detached worktree of ``ref`` under ``out/baseline/`` (made once)."""
    sha = subprocess.run(["git", "rev-parse", "--short", ref], capture_output=True, text=True, cwd=ROOT,
                         check=True).stdout.strip()
    tree = ROOT / "out" / "baseline" / sha
    if not tree.exists():
        subprocess.run(["git", "worktree", "add", "--detach", str(tree), sha], cwd=ROOT, check=True,
                       capture_output=True)
    return tree


def child(level: int, Re: float, tag: str, expect: str) -> dict:
    """One LQR in this process (its code from ``PYTHONPATH``): the row as a dict, K saved as ``K_<tag>.npy``."""
    import descriptorlqr
    from descriptorlqr.io import load_npz

    where = Path(descriptorlqr.__file__).resolve()
    if not str(where).startswith(str(Path(expect).resolve())):
        raise RuntimeError(f"descriptorlqr came from {where}, not from {expect}")
    system = load_npz(_model_path(level, Re))
    t0 = time.perf_counter()
    res = system.lqr(lam=1.0, tol=1e-10, progress=False)
    seconds = time.perf_counter() - t0
    h = res.history
    np.save(OUT / f"K_{tag}.npy", res.K)
    return {"lqr_seconds": seconds, "method": h.method, "timings": h.timings, "profile": getattr(h, "profile", {}),
            "solver": h.solver, "steps": [s.get("adi_steps") for s in h.steps], "shifts": int(len(h.shifts)),
            "shift_strategy": [s.get("shift_strategy") for s in h.steps],
            "shift_memory": h.shift_memory, "certified_residual": h.certified_residual, "converged": h.converged,
            "closed_loop_max_real": float(res.E.real.max()), "K0": h.K0_source,
            "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}


def launch(level: int, Re: float, code: Path, tag: str) -> dict:
    """:func:`child` in a fresh interpreter with ``code`` first on the path."""
    row_file = OUT / f"row_{os.getpid()}.json"
    env = {**os.environ, "PYTHONPATH": str(code)}
    cmd = [sys.executable, __file__, "--child", "--level", str(level), "--re", str(Re), "--tag", tag,
           "--code", str(code), "--row", str(row_file)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    if proc.returncode != 0:
        return {"error": f"exit {proc.returncode}", "output": (proc.stdout + proc.stderr).strip().splitlines()[-12:]}
    row = json.loads(row_file.read_text())
    row_file.unlink()
    return row


def k_difference(tag: str, reference: str) -> float:
    K, K0 = np.load(OUT / f"K_{tag}.npy"), np.load(OUT / f"K_{reference}.npy")
    return float(np.linalg.norm(K - K0) / np.linalg.norm(K0))


PHASES = ("initial_feedback", "shifts", "radi", "newton", "certificate", "closed_loop")


def _phase_cells(run: dict) -> str:
    cells = []
    for name in PHASES:
        if name not in run["timings"]:
            continue
        p = run["profile"].get(name)
        detail = (f" ({p['solve_calls']} solves {p['solve_seconds']:.2f} s, {p['factorizations']} fact. "
                  f"{p['factor_seconds']:.2f} s, other {p['other_seconds']:.2f} s)") if p else ""
        cells.append(f"{name} {run['timings'][name]:.2f} s{detail}")
    return "; ".join(cells)


def markdown(record: dict) -> str:
    lines = [f"baseline {record['baseline']}, this checkout {record['commit']}", "",
             "| level | n_v | Re | version | LQR [s] (each repeat) | median | ratio baseline / this | steps | shifts | "
             "factorizations | residual | ‖K − K_baseline‖/‖K_baseline‖ | peak RSS [GiB] | machine before |",
             "|" + "---|" * 14]
    for r in record["rows"]:
        for version in ("baseline", "this"):
            runs = [x for x in r[version] if "error" not in x]
            if not runs:
                lines.append(f"| {r['level']} | {r['n_v']} | {r['Re']:g} | {version} | failed: "
                             f"{r[version][0]['output'][-1] if r[version] else ''} |" + " |" * 9)
                continue
            times = [x["lqr_seconds"] for x in runs]
            base_times = [x["lqr_seconds"] for x in r["baseline"] if "error" not in x]
            ratio = f"{np.median(base_times) / np.median(times):.2f}" if version == "this" and base_times else ""
            last = runs[-1]
            dk = ", ".join(f"{x.get('K_difference', float('nan')):.1e}" for x in runs) if version == "this" else ""
            lines.append(f"| {r['level']} | {r['n_v']} | {r['Re']:g} | {version} | "
                         f"{', '.join(f'{t:.2f}' for t in times)} | {np.median(times):.2f} | {ratio} | "
                         f"{sum(s or 0 for s in last['steps'])} | {last['shifts']} | "
                         f"{last['solver']['factorizations']} | "
                         f"{last['certified_residual']:.1e} | {dk} | {last['peak_rss_bytes'] / 2**30:.2f} | "
                         f"{', '.join(str(m['sparse_solve_ms']) for m in r['machine'])} ms |")
    lines += ["", "Phases of the last repeat (solves, factorisations and the rest where the code records them):", ""]
    for r in record["rows"]:
        for version in ("baseline", "this"):
            runs = [x for x in r[version] if "error" not in x]
            if runs:
                lines.append(f"- level {r['level']}, Re {r['Re']:g}, {version}: {_phase_cells(runs[-1])}")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--levels", type=int, nargs="+", default=[1])
    ap.add_argument("--re", type=float, nargs="+", default=[500.0])
    ap.add_argument("--baseline", default="main", help="git ref of the code to compare with")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", default="out/benchmarks/floor")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--level", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--tag", help=argparse.SUPPRESS)
    ap.add_argument("--code", help=argparse.SUPPRESS)
    ap.add_argument("--row", help=argparse.SUPPRESS)
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    if args.child:
        Path(args.row).write_text(json.dumps(child(args.level, args.re[0], args.tag, args.code), default=float))
        return 0
    sys.path.insert(0, str(Path(__file__).parent))
    from lqr_levels import machine_speed, provenance

    base = baseline_tree(args.baseline)
    record = {"baseline": base.name, **provenance(), "argv": sys.argv[1:], "rows": []}
    stem = Path(args.out)
    for level in args.levels:
        for Re in args.re:
            row = {"level": level, "Re": Re, **ensure_model(level, Re), "baseline": [], "this": [], "machine": []}
            record["rows"].append(row)
            for rep in range(args.repeats):
                row["machine"].append(machine_speed())
                order = [("baseline", base), ("this", ROOT)]
                for version, code in order if rep % 2 == 0 else order[::-1]:
                    tag = f"L{level}_re{Re:g}_{version}_{rep}"
                    print(f"level {level} Re {Re:g} {version} (repeat {rep + 1}) ...", flush=True)
                    run = launch(level, Re, code, tag)
                    run["tag"] = tag
                    row[version].append(run)
                    print(f"  {run.get('lqr_seconds', float('nan')):.2f} s" if "error" not in run
                          else f"  failed: {run['output'][-3:]}", flush=True)
                ok = [x for x in row["baseline"] if "error" not in x]
                for run in row["this"]:
                    if "error" not in run and ok:
                        run["K_difference"] = k_difference(run["tag"], ok[0]["tag"])
                stem.with_suffix(".json").write_text(json.dumps(record, indent=2, default=float))
                stem.with_suffix(".md").write_text(markdown(record))
    record["machine_after"] = machine_speed()
    stem.with_suffix(".json").write_text(json.dumps(record, indent=2, default=float))
    stem.with_suffix(".md").write_text(markdown(record))
    print(markdown(record))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
