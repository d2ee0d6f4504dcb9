"""Where the time of a default ``lqr`` goes, outside the iteration and in it: this tree and a baseline (issue 39).

    python benchmarks/work_around_solve.py [--baseline-tree ../baseline] [--rows 1 2 3 4] [--rebuild]
        [--out out/benchmarks/work_around_solve]

Four systems, each built once in this tree and saved with ``save_npz`` under
``out/benchmarks/work_around_solve/`` (``--rebuild`` builds them again), so that both trees solve
the same data:

1. the flow of ``von_karman(level=1, Re=500)`` with its search hints (``search_shifts``);
2. the same matrices written with ``save_mtx`` and read back with ``load_mtx``: no search hints;
3. a stable ODE with SPD ``E``: P1 heat conduction on the unit square (scikit-fem, 72 × 72 nodes),
   ``E`` the mass matrix, ``A = −(stiffness + Robin boundary mass)``, three Robin boundary
   inputs (the ambient temperature on a part of the boundary), three subdomain averages;
4. a stable index-2 Stokes DAE: ``synthetic.oseen_square(3, growth=0)`` (the refinement whose
   ``n_v`` is closest to 3120: refinements 3, 4, 5 give 1922, 7938, 32258).

For each row, this tree and then the baseline's (``--baseline-tree``) run one snippet in a fresh
interpreter: it loads the file and runs ``sys.lqr(lam=1.0)`` (default method and tolerance), twice,
each time on a fresh load, and keeps the faster run: its wall time, the seconds and solve calls of
each phase of ``history.profile``, and its K (a temporary ``.npy``), whose largest relative
difference between the trees the table gives.  The iteration is every phase but
``initial_feedback``, ``shifts``, ``certificate`` and ``closed_loop`` (``radi``, or Newton-ADI's);
"outside the iteration" is ``1 − iteration seconds / total``.  Writes ``<out>.json`` and ``<out>.md``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from baseline_tree import comparison_arguments, run_in_tree, write_results  # noqa: E402

HERE = Path(__file__).resolve().parents[1]
DATA = HERE / "out" / "benchmarks" / "work_around_solve"

#: Row number: (name in the table, file of the saved system).
ROWS = {
    1: ("own level 1, Re 500", "level1_re500.npz"),
    2: ("level-1 data from Matrix Market files, no search hints", "level1_re500_mtx.npz"),
    3: ("a stable ODE with SPD E (n 5184)", "heat_p1_72.npz"),
    4: ("a stable index-2 Stokes DAE (n_v 1922)", "stokes_square_3.npz"),
}

#: The phases that are not the iteration; ``shifts`` goes with K0 in the table.
K0_PHASES, AFTER_PHASES = ("initial_feedback", "shifts"), ("certificate", "closed_loop")

#: ``python -c SNIPPET system.npz K.npy``: two fresh loads and default LQRs; the faster one's row.
SNIPPET = r"""
path, kfile = sys.argv[1], sys.argv[2]
best, totals, Ks = None, [], []
for _ in range(2):
    system = load_npz(path)
    t0 = time.perf_counter()
    res = system.lqr(lam=1.0)
    seconds = time.perf_counter() - t0
    h = res.history
    totals.append(seconds)
    Ks.append(np.asarray(res.K))
    if best is None or seconds < best["total"]:
        np.save(kfile, res.K)
        best = {"ok": True, "total": seconds, "method": h.method, "converged": bool(h.converged),
                "certified_residual": float(h.certified_residual), "K0_source": str(h.K0_source),
                "open_loop_unstable": [[complex(z).real, complex(z).imag] for z in h.open_loop_unstable],
                "phases": {k: {"seconds": float(v["seconds"]), "solve_calls": int(v["solve_calls"])}
                           for k, v in h.profile.items()},
                "n_v": system.n_v, "n_p": system.n_p, "inputs": system.ninputs, "outputs": system.noutputs,
                "search_shifts": len(system.search_shifts), "kfile": kfile}
    del system, res, h
best["totals"] = totals
best["repeat_K_difference"] = float(np.linalg.norm(Ks[0] - Ks[1]) / np.linalg.norm(Ks[1]))
print(json.dumps(best))
"""


def heat_system():
    """P1 heat conduction on the unit square: ``E`` mass, ``A = −(K + α M_Γ)``, Robin inputs, subdomain averages."""
    import skfem
    from skfem.helpers import dot, grad

    from descriptorlqr import DescriptorSystem

    mesh = skfem.MeshTri.init_tensor(np.linspace(0, 1, 72), np.linspace(0, 1, 72))
    element = skfem.ElementTriP1()
    basis = skfem.Basis(mesh, element)

    @skfem.BilinearForm
    def mass(u, v, w):
        return u * v

    @skfem.BilinearForm
    def stiffness(u, v, w):
        return dot(grad(u), grad(v))

    alpha = 1.0  # heat-transfer coefficient of the whole boundary
    M, K = skfem.asm(mass, basis).tocsr(), skfem.asm(stiffness, basis).tocsr()
    boundary_mass = alpha * skfem.asm(mass, skfem.FacetBasis(mesh, element)).tocsr()
    A = -(K + boundary_mass)
    parts = [lambda x: np.isclose(x[0], 0.0),                      # the left wall
             lambda x: np.isclose(x[1], 0.0),                      # the bottom wall
             lambda x: np.isclose(x[0], 1.0) & (x[1] > 0.5)]       # the upper half of the right wall
    ones = np.ones(basis.N)
    B = np.column_stack([alpha * skfem.asm(mass, skfem.FacetBasis(mesh, element, facets=mesh.facets_satisfying(p)))
                         @ ones for p in parts])
    boxes = [(0.0, 0.5, 0.0, 0.5), (0.5, 1.0, 0.0, 0.5), (0.25, 0.75, 0.5, 1.0)]
    rows = []
    for x0, x1, y0, y1 in boxes:
        @skfem.LinearForm
        def average(v, w, x0=x0, x1=x1, y0=y0, y1=y1):
            x, y = w.x
            return v * ((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)).astype(float)
        rows.append(skfem.asm(average, basis) / ((x1 - x0) * (y1 - y0)))
    return DescriptorSystem(M, A, np.zeros((basis.N, 0)), B, np.vstack(rows))


def build(rows: list[int], rebuild: bool) -> dict:
    """The saved system of every row (built where missing or ``rebuild``), and notes on how row 2 was made."""
    import descriptorlqr
    from descriptorlqr.io import load_mtx, save_mtx, save_npz
    from descriptorlqr.synthetic import oseen_square

    paths, notes, flow = {}, {}, []

    def level1():
        if not flow:
            flow.append(descriptorlqr.von_karman(level=1, Re=500).sys)
        return flow[0]

    for row in rows:
        path = DATA / ROWS[row][1]
        paths[row] = path
        if path.exists() and not rebuild:
            continue
        if row == 1:
            system = level1()
            if not system.search_shifts:
                raise RuntimeError("von_karman(level=1, Re=500) carries no search hints")
        elif row == 2:
            original = level1()
            prefix = DATA / "level1_re500_mtx" / "sys_"
            save_mtx(original, prefix)
            system = load_mtx(prefix)
            if system.search_shifts != ():
                raise RuntimeError(f"load_mtx gave search hints {system.search_shifts}")
            notes[row] = max(float(abs(getattr(system, m) - getattr(original, m)).max()
                                   / abs(getattr(original, m)).max()) for m in ("M", "A", "G", "B", "C"))
        elif row == 3:
            system = heat_system()
        else:
            system = oseen_square(3, growth=0.0)
        save_npz(system, path)
        print(f"saved row {row}: {path.relative_to(HERE)}, {system!r}", flush=True)
    return {"paths": paths, "mtx_roundtrip": notes.get(2)}


def split(row: dict) -> dict:
    """Seconds and solves of K0 (with the shifts), the iteration, the certificate and the closed-loop check."""
    parts = {"K0": K0_PHASES, "certificate": ("certificate",), "closed_loop": ("closed_loop",)}
    phases = row["phases"]
    out = {key: (sum(phases[p]["seconds"] for p in names if p in phases),
                 sum(phases[p]["solve_calls"] for p in names if p in phases)) for key, names in parts.items()}
    iteration = [p for p in phases if p not in K0_PHASES + AFTER_PHASES]
    out["iteration"] = (sum(phases[p]["seconds"] for p in iteration), sum(phases[p]["solve_calls"] for p in iteration))
    out["iteration_phases"] = iteration
    out["outside"] = 1.0 - out["iteration"][0] / row["total"]
    return out


def table_line(name: str, tree: str, row: dict) -> str:
    """One line of the table (or the error of the run)."""
    if not row.get("ok"):
        return f"| {name} | {tree} | failed: {row.get('error', '?').replace('|', '/')} |" + " |" * 5
    s = split(row)

    def cell(key):
        return f"{s[key][0]:.2f} s, {s[key][1]}"
    return (f"| {name} | {tree} | {row['total']:.2f} s | {cell('K0')} | {cell('iteration')} | {cell('certificate')} | "
            f"{cell('closed_loop')} | {100 * s['outside']:.0f} % |")


def difference(a: dict | None, b: dict | None) -> float | None:
    """``‖K_a − K_b‖ / ‖K_b‖`` of two runs (``None`` unless both succeeded)."""
    if not (a and b and a.get("ok") and b.get("ok")):
        return None
    Ka, Kb = np.load(a["kfile"]), np.load(b["kfile"])
    if Ka.shape != Kb.shape:
        return float("inf")
    return float(np.linalg.norm(Ka - Kb) / np.linalg.norm(Kb))


def main() -> int:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--rows", type=int, nargs="+", default=sorted(ROWS), choices=sorted(ROWS))
    pre.add_argument("--rebuild", action="store_true")
    own, rest = pre.parse_known_args()
    sys.argv[1:] = rest
    args = comparison_arguments(__doc__, "out/benchmarks/work_around_solve")
    saved = build(own.rows, own.rebuild)
    base_tree = args.baseline_tree.resolve() if args.baseline_tree else None
    lines = ["| system | tree | total | K0 and shifts (s, solves) | iteration (s, solves) | certificate (s, solves) | "
             "closed-loop check (s, solves) | outside the iteration |", "|" + "---|" * 8]
    notes, rows = [], []
    with tempfile.TemporaryDirectory() as tmp:
        runs = {}
        for number in own.rows:
            name, _ = ROWS[number]
            path = saved["paths"][number]
            now = run_in_tree(HERE, SNIPPET, str(path), str(Path(tmp) / f"K{number}_now.npy"))
            base = (run_in_tree(base_tree, SNIPPET, str(path), str(Path(tmp) / f"K{number}_baseline.npy"))
                    if base_tree else None)
            runs[number] = (now, base)
            print(f"row {number} done: now {now.get('total', now.get('error'))}, "
                  f"baseline {base.get('total', base.get('error')) if base else '–'}", flush=True)
            lines.append(table_line(f"{number}. {name}", "now", now))
            if base is not None:
                lines.append(table_line(f"{number}. {name}", "baseline", base))
            record = {"row": number, "system": name, "file": str(path.relative_to(HERE)), "now": now,
                      "baseline": base, "K_difference": difference(now, base)}
            for key, run in (("now", now), ("baseline", base)):
                if run and run.get("ok"):
                    record[f"{key}_split"] = split(run)
            if number == 2 and saved["mtx_roundtrip"] is not None:
                record["mtx_roundtrip"] = saved["mtx_roundtrip"]
            if number == 2 and 1 in runs:
                record["K_difference_from_row_1"] = difference(now, runs[1][0])
            rows.append(record)
            ok = now if now.get("ok") else base if base and base.get("ok") else None
            note = f"- row {number}: "
            if base is not None:
                d = record["K_difference"]
                note += "‖K_now − K_base‖/‖K_base‖ " + ("–" if d is None else f"{d:.1e}") + "; "
            if ok:
                unstable = len(ok["open_loop_unstable"])
                note += (f"n_v {ok['n_v']}, n_p {ok['n_p']}, {ok['inputs']} inputs, {ok['outputs']} outputs, "
                         f"{ok['search_shifts']} search hints, {unstable or 'no'} unstable open-loop eigenvalue"
                         f"{'s' if unstable != 1 else ''}; method "
                         + " / ".join(f"{r['method']} (certified {r['certified_residual']:.1e}, "
                                      f"converged {r['converged']}, the two runs {r['totals'][0]:.2f}, "
                                      f"{r['totals'][1]:.2f} s)" for r in (now, base) if r and r.get("ok")))
            if record.get("K_difference_from_row_1") is not None:
                note += f"; K differs from row 1's by {record['K_difference_from_row_1']:.1e}"
            notes.append(note)
    text = "\n".join(lines + ["", "K0 and shifts: the phases initial_feedback and shifts; the iteration: every other "
                              "phase but certificate and closed_loop; each tree's faster of two runs (now, then "
                              "baseline, row by row).", ""] + notes)
    write_results(args.out, rows, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
