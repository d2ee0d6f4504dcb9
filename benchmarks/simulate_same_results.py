"""Same results before and after a refactoring of the simulation: every array and count of ``simulate``.

Runs :func:`descriptorlqr.flows.simulate.simulate` on the vortex street of level 0 at Re 300 with
both schemes and their default ``dt``: uncontrolled (with an ``observe`` hook and snapshots), under
the state feedback of ``lqr(lam=1)``, under a full-order LQG compensator, from a strong
perturbation, and checkpointed runs stopped halfway and resumed; and with steps beyond the IMEX
limit, where the semi-implicit scheme refactorises its preconditioner and solves steps exactly
(the IMEX one blows up).  Each run's ``t``, ``y``, ``u``, ``energy``, ``observed`` and snapshots
go to one ``.npz`` file with its ``meta`` (without the wall time) and its warnings; a run that
raises is recorded by its error message.  With ``--compare`` it reads a file written before and
reports, per run, the largest relative difference of the arrays and whether ``meta`` (GMRES
iterations, refactorisations, warnings, ...) is the same; the exit status is 1 when any array
differs by more than ``--rtol`` or anything else differs.

    python benchmarks/simulate_same_results.py --save out/simulate_same/before.npz
    python benchmarks/simulate_same_results.py --save out/simulate_same/after.npz --compare out/simulate_same/before.npz
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import descriptorlqr as dl
from descriptorlqr.compensator import LQGCompensator
from descriptorlqr.equations.filter import lqe
from descriptorlqr.flows.simulate import SCHEMES, initial_perturbation, simulate

#: End time of every run (the default ``dt`` of each scheme).
T = 2.5


def _pressure_and_rate(t, v, p, dvdt):
    """An ``observe`` hook that reads the total pressure and the velocity rate at a few DOFs."""
    rate = np.zeros(3) if dvdt is None else dvdt[:3]
    return np.concatenate([[t], p[:3], v[:3], rate])


def _checkpointed(model, K, scheme: str, T: float, every: int, **options):
    """A run to ``T / 2`` that writes checkpoints, then the run to ``T`` that resumes from the last one."""
    with tempfile.TemporaryDirectory() as folder:
        ck = Path(folder) / "ck.npz"
        simulate(model, K, T=T / 2, checkpoint=ck, checkpoint_every=every, scheme=scheme, progress=False, **options)
        return simulate(model, K, T=T, checkpoint=ck, checkpoint_every=every, scheme=scheme, progress=False,
                        **options)


def design(model, reference: Path | None) -> dict:
    """The state feedback ``K`` of ``lqr(lam=1)`` and the filter gain ``L`` of the LQG compensator.

    Read from ``reference`` when given: the Riccati solvers may choose their steps by timed
    costs, so a new solve need not give the same gains to the last digit.
    """
    if reference is not None:
        with np.load(reference) as f:
            return {"K": f["design__K"], "L": f["design__L"]}
    return {"K": model.sys.lqr(lam=1.0).K, "L": lqe(model.sys, rv=1e-2, method="radi").K}


def _cases(model, scheme: str, K: np.ndarray, L: np.ndarray) -> dict:
    """``{name: run}`` of one scheme: each ``run()`` returns a :class:`SimulationResult`."""
    lqg = LQGCompensator(model.sys, K, L, feedthrough=model.feedthrough)
    strong, violent = initial_perturbation(model, 2.0), initial_perturbation(model, 5.0)
    options = {"scheme": scheme, "progress": False}
    return {
        "none": lambda: simulate(model, None, T=T, observe=_pressure_and_rate, snapshot_times=[0.0, 1.0, T],
                                 **options),
        "state_feedback": lambda: simulate(model, K, T=T, **options),
        "lqg": lambda: simulate(model, lqg, T=T, record_every=2, **options),
        "strong": lambda: simulate(model, None, T=T, z0=strong, **options),
        "resumed": lambda: _checkpointed(model, K, scheme, T, 25, z0=strong, observe=_pressure_and_rate),
        "lqg_resumed": lambda: _checkpointed(model, lqg, scheme, T, 25, z0=strong),
        # beyond the IMEX limit: the semi-implicit preconditioner is refactorised, steps are solved exactly
        "refactoring": lambda: simulate(model, None, T=5.0, dt=0.25, z0=violent, observe=_pressure_and_rate,
                                        **options),
        "refactoring_resumed": lambda: _checkpointed(model, None, scheme, 3.0, 5, dt=0.1, z0=violent),
    }


def runs(model, gains: dict) -> dict:
    out = {"design": {"arrays": gains, "meta": {}}}
    for scheme in SCHEMES:
        for name, case in _cases(model, scheme, gains["K"], gains["L"]).items():
            key = f"{scheme}_{name}"
            start = time.perf_counter()
            out[key] = _outcome(case)
            print(f"{key} ({time.perf_counter() - start:.1f} s): {len(out[key]['arrays'].get('t', []))} samples, "
                  f"{out[key]['meta']}", flush=True)
    return out


def _outcome(case) -> dict:
    """The arrays, ``meta`` (without the wall time) and warnings of a run, or the error it raised."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            res = case()
        except Exception as exc:  # noqa: BLE001  (an error is a result to compare, too)
            res, error = None, f"{type(exc).__name__}: {exc}"
    meta = {"warnings": [str(w.message) for w in caught]}
    if res is None:
        return {"arrays": {}, "meta": {**meta, "error": error}}
    meta.update((k, v) for k, v in res.meta.items() if k != "wall_seconds")
    return {"arrays": {"t": res.t, "y": res.y, "u": res.u, "energy": res.energy, "observed": res.observed,
                       **{f"snap_{s:g}": v for s, v in res.snapshots.items()}}, "meta": meta}


def save(path: Path, results: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f"{key}__{name}": a for key, r in results.items() for name, a in r["arrays"].items()}
    meta = {key: r["meta"] for key, r in results.items()}
    np.savez(path, meta=json.dumps(meta), **arrays)


def _relative_difference(now: np.ndarray, before: np.ndarray) -> float:
    if now.shape != before.shape:
        return np.inf
    scale = np.abs(before).max() if before.size else 0.0
    return float(np.abs(now - before).max() / scale) if scale > 0 else float(np.abs(now).max(initial=0.0))


def compare(results: dict, reference: Path, rtol: float) -> bool:
    with np.load(reference) as f:
        meta = json.loads(str(f["meta"]))
        same = set(results) == set(meta)
        for key, now in results.items():
            names = {k.split("__", 1)[1] for k in f.files if k.startswith(f"{key}__")}
            if names != set(now["arrays"]):
                diff = np.inf
            else:
                diff = max((_relative_difference(a, f[f"{key}__{name}"]) for name, a in now["arrays"].items()),
                           default=0.0)
            meta_equal = json.loads(json.dumps(now["meta"])) == meta.get(key)
            ok = diff <= rtol and meta_equal
            same &= ok
            detail = "" if meta_equal else f" (before {meta.get(key)}, now {now['meta']})"
            print(f"{key:34s} largest rel. array difference {diff:.2e}  meta {'same' if meta_equal else 'DIFFERENT'}"
                  f"{detail}  {'ok' if ok else 'CHANGED'}")
    return same


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--save", type=Path, required=True, help="where to write this run's arrays and meta (.npz)")
    parser.add_argument("--compare", type=Path, help="a file written before, to compare with")
    parser.add_argument("--rtol", type=float, default=1e-13, help="largest relative array difference accepted")
    args = parser.parse_args()
    model = dl.von_karman(level=0, Re=300)
    results = runs(model, design(model, args.compare))
    save(args.save, results)
    if args.compare is not None and not compare(results, args.compare, args.rtol):
        sys.exit(1)


if __name__ == "__main__":
    main()
