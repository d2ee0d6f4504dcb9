"""A sweep one row after another against the same sweep on Dask workers, in one command.

The grid (default: level 1, Re 100 200 300 400 500, λ 1, RADI) runs twice through
:func:`descriptorlqr.sweep.run_sweep`: serially in this process with its default BLAS threads
(every core), then on a local cluster of ``--workers`` (default 2) worker processes with one
BLAS thread each.  The machine-speed figures (``lqr_levels.machine_speed``) are measured before
and after.  The worker run's wall time is the sweep's (connection and rows); starting the
cluster is timed apart.

``--kill-one-worker``: once the first row of the worker run is in, the other worker process is
killed with SIGKILL while it solves its row.  The report gives the rows delivered before the
kill and in the file at the end, the rows delivered twice (duplicates, must be 0) and the grid
rows missing from the file (lost, must be 0), and each row's attempt (2: it ran again after the
kill).

Writes ``out/benchmarks/sweep_workers.json`` and ``.md`` (and the two sweep files in
``out/benchmarks/sweep_workers/``, made anew each time).

    python benchmarks/sweep_workers.py
    python benchmarks/sweep_workers.py --kill-one-worker
    python benchmarks/sweep_workers.py --levels 0 --re 60 80 100 --kill-one-worker   # a quick check
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from lqr_levels import machine_speed, provenance  # noqa: E402

from descriptorlqr.sweep import SweepGrid, local_cluster, run_sweep  # noqa: E402


def _worker_run(grid: SweepGrid, path: Path, workers: int, kill: bool) -> tuple:
    """The sweep on a fresh local cluster: its result, the cluster's start time, the deliveries, the kill."""
    from distributed import Client

    delivered, killed = [], {}
    t0 = time.perf_counter()
    with local_cluster(workers) as cluster:
        start = time.perf_counter() - t0
        with Client(cluster) as client:
            pids = client.run(os.getpid)

        def on_row(row: dict) -> None:
            delivered.append(row["key"])
            if kill and not killed:  # a worker other than the one that delivered: it is solving a row now
                address, pid = next((a, p) for a, p in pids.items() if a != row["worker"]["address"])
                os.kill(pid, signal.SIGKILL)
                killed.update(address=address, pid=pid, rows_before=len(delivered), at_seconds=time.perf_counter() - t0)

        result = run_sweep(grid, path, scheduler=cluster.scheduler_address, on_row=on_row)
    return result, start, delivered, killed


def _row(r: dict) -> dict:
    return {"status": r["status"], "seconds": r["seconds"].get("total"), "K_norm": r["K_norm"],
            "worker": (r["worker"] or {}).get("address"), "pid": (r["worker"] or {}).get("pid"),
            "attempt": r["attempt"], "threads": r["threads"], "error": r["error"]}


def markdown(report: dict) -> str:
    s, w = report["serial"], report["workers"]
    g = report["grid"]
    lines = [f"Grid: {len(report['keys'])} rows, {g['model']} levels {g['levels']}, Re {g['re']}, λ {g['lams']}, "
             f"{', '.join(g['methods'])}, tol {g['tol']:g}; machine before {report['machine_before']}, after "
             f"{report['machine_after']}.", "",
             "| run | processes x BLAS threads | wall [s] | sum of row times [s] | rows ok |", "|---|---|---|---|---|",
             f"| serial | 1 x {s['blas_threads']} | {s['wall_seconds']:.1f} | {s['row_seconds']:.1f} | {s['ok']} |",
             f"| Dask | {w['n']} x 1 | {w['wall_seconds']:.1f} (+ {w['cluster_start_seconds']:.1f} cluster start) | "
             f"{w['row_seconds']:.1f} | {w['ok']} |", "",
             f"Serial / Dask wall time: {report['speedup']:.2f}; largest relative ‖K‖_F difference "
             f"{report['max_K_norm_difference']:.1e}.", "",
             "| row | serial [s] | Dask [s] | worker | attempt |", "|---|---|---|---|---|"]
    for key in report["keys"]:
        a, b = s["rows"].get(key, {}), w["rows"].get(key, {})
        lines.append(f"| {key} | {a.get('seconds') or 0:.1f} | {b.get('seconds') or 0:.1f} | {b.get('worker')} | "
                     f"{b.get('attempt')} |")
    if report["kill"]:
        k = report["kill"]
        lines += ["", f"Killed worker {k['address']} (pid {k['pid']}) with SIGKILL {k['at_seconds']:.1f} s after the "
                      f"cluster started: rows before the kill {k['rows_before']}, rows in the file at the end "
                      f"{k['rows_after']} of {len(report['keys'])}, duplicates {k['duplicates']}, lost {k['lost']}, "
                      f"rows run again {k['rows_run_again']}."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--levels", type=int, nargs="+", default=[1])
    ap.add_argument("--re", type=float, nargs="+", default=[100, 200, 300, 400, 500])
    ap.add_argument("--lam", type=float, nargs="+", default=[1.0])
    ap.add_argument("--method", default="radi")
    ap.add_argument("--tol", type=float, default=1e-10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--kill-one-worker", action="store_true",
                    help="SIGKILL one worker once the first row of the Dask run is in")
    ap.add_argument("--out", default="out/benchmarks/sweep_workers")
    args = ap.parse_args(argv)
    if args.kill_one_worker and args.workers < 2:
        ap.error("--kill-one-worker needs --workers 2 or more (a survivor)")
    out = Path(args.out)
    folder = out  # the sweep files; the report is out.json and out.md
    grid = SweepGrid(levels=args.levels, re=args.re, lams=args.lam, methods=[args.method], tol=args.tol)
    keys = [t.key for t in grid.tasks()]
    for name in ("serial.json", "workers.json"):  # a measurement runs every row: no resume
        (folder / name).unlink(missing_ok=True)
    before = machine_speed()
    serial = run_sweep(grid, folder / "serial.json")
    parallel, start, delivered, killed = _worker_run(grid, folder / "workers.json", args.workers,
                                                     args.kill_one_worker)
    after = machine_speed()
    text = (folder / "workers.json").read_text()
    in_file = json.loads(text)["rows"]
    rows = {"serial": {k: _row(r) for k, r in serial.rows.items()}, "workers": {k: _row(r) for k, r in in_file.items()}}
    common = [k for k in keys if rows["serial"].get(k, {}).get("K_norm") and rows["workers"].get(k, {}).get("K_norm")]
    if killed:
        killed.update(rows_after=len(in_file), duplicates=len(delivered) - len(set(delivered)),
                      duplicates_in_file=sum(text.count(json.dumps(k) + ": {") > 1 for k in keys),
                      lost=len(set(keys) - set(in_file)),
                      rows_run_again=sum(r["attempt"] > 1 for r in in_file.values()),
                      killed_pid_delivered=any((r["worker"] or {}).get("pid") == killed["pid"]
                                               for r in in_file.values()))
    report = {
        "provenance": provenance(), "machine_before": before, "machine_after": after, "grid": grid.describe(),
        "keys": keys,
        "serial": {"wall_seconds": serial.seconds, "ok": len(serial.rows) - len(serial.failed),
                   "row_seconds": sum(r["seconds"] or 0 for r in rows["serial"].values()),
                   "blas_threads": max(max(r["threads"].values(), default=0) for r in rows["serial"].values()),
                   "rows": rows["serial"]},
        "workers": {"n": args.workers, "wall_seconds": parallel.seconds, "cluster_start_seconds": start,
                    "row_seconds": sum(r["seconds"] or 0 for r in rows["workers"].values()),
                    "ok": sum(r["status"] == "ok" for r in in_file.values()), "rows": rows["workers"]},
        "speedup": serial.seconds / parallel.seconds,
        "max_K_norm_difference": max((abs(rows["workers"][k]["K_norm"] - rows["serial"][k]["K_norm"])
                                      / rows["serial"][k]["K_norm"] for k in common), default=float("nan")),
        "kill": killed,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(report, indent=2))
    out.with_suffix(".md").write_text(markdown(report) + "\n")
    print(markdown(report))
    print(f"wrote {out.with_suffix('.json')} and {out.with_suffix('.md')}")
    return report


if __name__ == "__main__":
    main()
