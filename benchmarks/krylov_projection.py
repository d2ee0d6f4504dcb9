"""An extended Krylov projection method for the Riccati equation against the default LQR (issue 19, item 1).

The extended Krylov subspace method (EKSM: Simoncini 2007; for Riccati equations Heyouni and
Jbilou 2009, Simoncini, Szyld and Monsalve 2014) needs one factorisation (the saddle-point matrix
at shift 0) besides the mass matrix: its basis of ``ker Gᵀ`` grows by ``F c`` and ``F⁻¹ c`` from the
newest blocks, ``F = Πᵀ M⁻¹ Aᵀ`` (a mass saddle-point solve) and ``F⁻¹`` (a solve with
``[[Aᵀ, G], [Gᵀ, 0]]``), and the Riccati equation projected onto it is a small dense CARE. No
stabilising initial feedback and no shifts are needed. With ``V`` M-orthonormal,

    Ĥ Y + Y Ĥᵀ − Y B̂ B̂ᵀ Y + Ĉ Ĉᵀ = 0,   Ĥ = Vᵀ Aᵀ V,  B̂ = Vᵀ B,  Ĉ = Vᵀ C_p,

and since ``F V`` leaves ``span V`` only through ``F`` of the newest ``F``-block (``= V H + Q S Eᵀ``),
the residual of ``X = V Y Vᵀ`` is ``‖S Eᵀ Y‖₂`` in the coordinates of ``ker Gᵀ``. The returned
factor is then certified like every other (``equations.certify.riccati_residual``) and the
closed loop checked (``spectrum.closed_loop_spectrum``), as ``lqr`` does.

    python benchmarks/krylov_projection.py --levels 1 2 --re 100 300 500

Results: ``out/benchmarks/krylov_projection.json`` and ``.md``; the models of ``floor.py``.
"""

from __future__ import annotations

import argparse
import json
import sys as _sys
import time
from pathlib import Path

import numpy as np
import scipy.linalg as sla

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "out" / "benchmarks"


def eksm_riccati(sys, Cp: np.ndarray, *, tol: float = 1e-10, max_dim: int = 1000, care_every: int = 5) -> dict:
    """``Z`` with ``X = Z Zᵀ`` from the extended Krylov projection (``None`` if ``tol`` was not met
    within ``max_dim`` basis vectors), and what it took.

    The projected CARE is solved every ``care_every`` steps (its cost grows with the cube of the
    dimension); a projection that is not yet stabilisable (SciPy raises) just grows the basis.
    """
    from descriptorlqr.linalg.lowrank import extend_basis, mass_cholqr

    op, M = sys.operator, sys.M
    t0 = time.perf_counter()
    V, _ = mass_cholqr(op.solve_mass(Cp), M)
    V, _ = mass_cholqr(V, M)
    AV = sys.A.T @ V
    H = V.T @ AV
    newest_F = np.arange(V.shape[1])  # columns of the newest F-block (F c starts from c itself)
    newest_inv = V
    ref = float(np.linalg.eigvalsh(Cp.T @ op.solve_mass(Cp)).max())
    history, Y, care_seconds = [], None, 0.0
    step = 0
    while V.shape[1] < max_dim:
        step += 1
        w = op.solve_mass(sys.A.T @ V[:, newest_F])  # F · newest F-block
        Qf, _, S = extend_basis(V, w, M)
        if Y is not None:  # the residual of the last projected solution, in the basis [V, Qf]
            residual = float(np.linalg.norm(S @ Y[newest_F, :], 2)) / ref
            history.append({"step": step, "dim": V.shape[1], "residual": residual,
                            "seconds": time.perf_counter() - t0})
            print(f"  EKSM step {step}: dimension {V.shape[1]}, residual {residual:.2e}, "
                  f"{history[-1]['seconds']:.1f} s", flush=True)
            if residual <= tol:
                break
        start = V.shape[1]
        V = np.hstack([V, Qf])
        newest_F = np.arange(start, V.shape[1])
        w = op.solve(0.0, M @ newest_inv, transpose=True)  # F⁻¹ · newest inverse block
        Qi, _, _ = extend_basis(V, w, M)
        V = np.hstack([V, Qi])
        newest_inv = Qi
        AV_new = sys.A.T @ V[:, H.shape[0]:]
        H = np.block([[H, V[:, : H.shape[0]].T @ AV_new], [V[:, H.shape[0]:].T @ AV, V[:, H.shape[0]:].T @ AV_new]])
        AV = np.hstack([AV, AV_new])
        Y = None
        if step % care_every == 0:
            Bh, Ch = V.T @ sys.B, V.T @ Cp
            c0 = time.perf_counter()
            try:
                Y = sla.solve_continuous_are(H.T, Bh, Ch @ Ch.T, np.eye(Bh.shape[1]))
            except (np.linalg.LinAlgError, ValueError):
                Y = None
            care_seconds += time.perf_counter() - c0
    done = {"dim": V.shape[1], "steps": step, "history": history, "seconds": time.perf_counter() - t0,
            "care_seconds": care_seconds}
    if not history or history[-1]["residual"] > tol:
        return {"Z": None, **done}
    w, U = np.linalg.eigh(0.5 * (Y + Y.T))
    keep = w > 1e-15 * w.max()
    return {"Z": V @ (U[:, keep] * np.sqrt(w[keep])), **done}


def run(level: int, Re: float, tol: float) -> dict:
    from descriptorlqr.equations.certify import riccati_residual
    from descriptorlqr.io import load_npz
    from descriptorlqr.spectrum import closed_loop_spectrum

    _sys.path.insert(0, str(Path(__file__).parent))
    from floor import _model_path, ensure_model

    ensure_model(level, Re)
    row = {"level": level, "Re": Re}
    system = load_npz(_model_path(level, Re))
    t = time.perf_counter()
    res = system.lqr(lam=1.0, tol=tol, progress=False)
    h = res.history
    row["lqr"] = {"seconds": time.perf_counter() - t, "timings": h.timings, "certified": h.certified_residual,
                  "steps": h.steps[0].get("adi_steps"), "solve_calls": h.solver["solve_calls"],
                  "factorizations": h.solver["factorizations"]}
    system = load_npz(_model_path(level, Re))  # a fresh operator: no factorisation shared
    Cp = system.project_dual(system.C.T)
    t = time.perf_counter()
    out = eksm_riccati(system, Cp, tol=0.5 * tol)
    if out["Z"] is None:
        best = min(out["history"], key=lambda h: h["residual"]) if out["history"] else {}
        row["eksm"] = {"error": f"not converged: smallest residual {best.get('residual', float('nan')):.1e} at "
                                f"dimension {best.get('dim')} ({best.get('seconds', float('nan')):.1f} s); "
                                f"dimension {out['dim']} reached",
                       "seconds": time.perf_counter() - t, "history": out["history"]}
        return row
    c = time.perf_counter()
    cert = riccati_residual(system, out["Z"], Cp)
    cert_s = time.perf_counter() - c
    c = time.perf_counter()
    spec = closed_loop_spectrum(system, cert.K)
    loop_s = time.perf_counter() - c
    stats = system.operator.stats.as_dict()
    row["eksm"] = {"seconds": time.perf_counter() - t, "iteration_seconds": out["seconds"],
                   "care_seconds": out["care_seconds"], "certificate_seconds": cert_s, "closed_loop_seconds": loop_s,
                   "dim": out["dim"], "steps": out["steps"],
                   "rank": cert.rank, "certified": cert.residual, "last_residual": out["history"][-1]["residual"],
                   "closed_loop_max_real": float(spec.eigenvalues.real.max()), "unstable": int(spec.unstable.size),
                   "K_difference": float(np.linalg.norm(cert.K - res.K) / np.linalg.norm(res.K)),
                   "solve_calls": stats["solve_calls"], "factorizations": stats["factorizations"],
                   "history": out["history"]}
    return row


def markdown(rows: list[dict]) -> str:
    lines = ["| level | Re | default lqr [s] | RADI steps | EKSM [s] (iteration, CARE, certificate, closed loop) "
             "| dim | rank | EKSM certified | ‖K − K_lqr‖/‖K_lqr‖ | max Re λ |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        e, q = r["eksm"], r["lqr"]
        if "error" in e:
            lines.append(f"| {r['level']} | {r['Re']:g} | {q['seconds']:.2f} | {q['steps']} | failed after "
                         f"{e['seconds']:.1f} s: {e['error']} | | | | | |")
            continue
        lines.append(f"| {r['level']} | {r['Re']:g} | {q['seconds']:.2f} | {q['steps']} | {e['seconds']:.2f} "
                     f"({e['iteration_seconds']:.2f}, {e['care_seconds']:.2f}, {e['certificate_seconds']:.2f}, "
                     f"{e['closed_loop_seconds']:.2f}) | {e['dim']} | {e['rank']} | {e['certified']:.1e} | "
                     f"{e['K_difference']:.1e} | {e['closed_loop_max_real']:+.4f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--levels", type=int, nargs="+", default=[1])
    ap.add_argument("--re", type=float, nargs="+", default=[500.0])
    ap.add_argument("--tol", type=float, default=1e-10)
    ap.add_argument("--out", default=str(OUT / "krylov_projection"))
    args = ap.parse_args()
    _sys.path.insert(0, str(Path(__file__).parent))
    from lqr_levels import machine_speed, provenance

    record = {**provenance(), "argv": _sys.argv[1:], "machine_before": machine_speed(), "rows": []}
    stem = Path(args.out)
    stem.parent.mkdir(parents=True, exist_ok=True)
    for level in args.levels:
        for Re in args.re:
            print(f"level {level} Re {Re:g} ...", flush=True)
            record["rows"].append(run(level, Re, args.tol))
            stem.with_suffix(".json").write_text(json.dumps(record, indent=2, default=float))
    record["machine_after"] = machine_speed()
    stem.with_suffix(".json").write_text(json.dumps(record, indent=2, default=float))
    stem.with_suffix(".md").write_text(markdown(record["rows"]))
    print(markdown(record["rows"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
