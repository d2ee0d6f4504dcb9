"""Bad or edge-case input (files, checkpoints, arguments), each run here and in a baseline checkout.

    python benchmarks/files_cases.py [--baseline-tree ../baseline] [--out out/files_cases/table]

Each case is one snippet run in a fresh interpreter (this tree, and the baseline's with
``--baseline-tree``); it prints what happened: what the call returned (the value loaded, what a
resumed run gave, the warning given), or the first line of the error raised.  Every file is
written in a temporary folder, and ``HOME`` is a temporary folder too (gmsh reads and writes
its configuration there).  Writes ``<out>.json`` and the table ``<out>.md``
(case | before (baseline commit) | now).
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from baseline_tree import comparison_arguments, run_in_tree, write_results  # noqa: E402

#: Shared by every snippet: a private HOME, temporary files, a small system and its result file, the
#: square ``.geo`` of tests/test_geo_script.py, the level-0 vortex street, and the reporters.
SETUP = r"""
import os, signal, subprocess, tempfile
from pathlib import Path
os.environ["HOME"] = tempfile.mkdtemp()  # gmsh's configuration files: never the developer's own
import descriptorlqr as dl
from descriptorlqr import synthetic
from descriptorlqr.io import load_feedback, load_result, save_result
SQUARE = '''Point(1) = {0, 0, 0, 0.5}; Point(2) = {1, 0, 0, 0.5}; Point(3) = {1, 1, 0, 0.5}; Point(4) = {0, 1, 0, 0.5};
Line(1) = {1, 2}; Line(2) = {2, 3}; Line(3) = {3, 4}; Line(4) = {4, 1};
Curve Loop(1) = {1, 2, 3, 4}; Plane Surface(1) = {1};
Physical Curve("walls") = {1, 2, 3, 4}; Physical Surface("fluid") = {1};
'''
def tmp(name):
    return Path(tempfile.mkdtemp()) / name
def write(name, text):
    path = tmp(name)
    path.write_text(text)
    return path
def small():
    return synthetic.random_ode(12, unstable=[0.3], seed=0)
def result_file():
    path = save_result(small().lqr(), tmp("K.npz"))
    with np.load(path) as f:
        return path, {k: f[k] for k in f.files}
def model(Re=300):
    return dl.von_karman(level=0, Re=Re)
def sim(*args, **kwargs):
    from descriptorlqr.flows.simulate import simulate
    return simulate(*args, progress=False, **kwargs)
def mesh(path):
    from descriptorlqr.flows.mesh import mesh_from_gmsh
    return mesh_from_gmsh(path)
def rel(a, b):
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(np.asarray(b)))
def err(exc):
    return f"{type(exc).__name__}: {' '.join(str(exc).split())[:110]}"
def attempt(fn):
    try:
        return fn()
    except Exception as exc:
        return err(exc)
def warned(fn):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = attempt(fn)
    return (" ".join(str(caught[0].message).split())[:80] if caught else "no warning"), out
def report(value):
    print(json.dumps({"ok": True, "result": value}))
try:
    exec(sys.argv[1])
except Exception as exc:
    print(json.dumps({"ok": False, "error": err(exc)}))
"""

#: The slow writer of the kill test: save_result with numpy's array writer pausing after the first array.
CHILD = """
import sys, time, numpy.lib.format as fmt
from descriptorlqr import synthetic
from descriptorlqr.io import save_result
res = synthetic.random_ode(12, unstable=[0.3], seed=1).lqr()
write = fmt.write_array
def slow(*args, **kwargs):
    write(*args, **kwargs)
    print("writing", flush=True)
    time.sleep(30)
fmt.write_array = slow
save_result(res, sys.argv[1])
"""


def _s(text: str) -> str:
    return textwrap.dedent(text).strip("\n")


#: ``(case shown in the table, snippet)``; a snippet reports one string.
CASES = [
    ("Matrix Market `symmetric` header, both triangles listed (off-diagonal 2.0): `load_feedback`", _s("""
        p = write("both.mtx", "%%MatrixMarket matrix coordinate real symmetric\\n2 2 4\\n"
                  "1 1 1.0\\n2 1 2.0\\n1 2 2.0\\n2 2 3.0\\n")
        report(f"loaded, K[0,1] = {load_feedback(p)[0, 1]}")
    """)),
    ("Matrix Market `integer` header, an entry 1.2969", _s("""
        p = write("int.mtx", "%%MatrixMarket matrix array integer general\\n2 1\\n3\\n1.2969\\n")
        report(f"loaded, K[1,0] = {load_feedback(p)[1, 0]}")
    """)),
    ("Matrix Market file cut inside its last number (`1.5e-0`, meant 1.5e-03)", _s("""
        p = write("cut.mtx", "%%MatrixMarket matrix array real general\\n2 1\\n1.0\\n1.5e-0")
        report(f"loaded, K[1,0] = {load_feedback(p)[1, 0]}")
    """)),
    ("`save_result(res, path, converged=False)`: metadata over the result's own field", _s("""
        res = small().lqr()
        back = load_result(save_result(res, tmp("K.npz"), converged=False))
        report(f"saved; loaded metadata converged = {back.metadata['converged']}, "
               f"history converged = {back.history.converged}")
    """)),
    ("result file with NaN in K: `load_result`", _s("""
        path, arrays = result_file()
        arrays["K"][0, 0] = np.nan
        np.savez(path, **arrays)
        report(f"loaded, K[0,0] = {load_result(path).K[0, 0]}")
    """)),
    ("result file whose K has the wrong shape beside its factor: `load_result`", _s("""
        path, arrays = result_file()
        arrays["K"] = arrays["K"][:, :-1]
        np.savez(path, **arrays)
        back = load_result(path)
        report(f"loaded, K {back.K.shape} beside Z {back.S.Z.shape}")
    """)),
    ("result file whose history says `steps: 'abc'`: `load_result(...).history.table()`", _s("""
        path, arrays = result_file()
        fields = json.loads(str(arrays["history"]))
        fields["steps"] = "abc"
        arrays["history"] = np.array(json.dumps(fields))
        np.savez(path, **arrays)
        table = load_result(path).history.table()
        report(f"table: {' '.join(str(table).split())[:70]!r}")
    """)),
    ("`save_result` over a valid file, killed (SIGKILL) mid-write: `load_result`", f"CHILD = {CHILD!r}\n" + _s("""
        path, arrays = result_file()
        child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True)
        started = child.stdout.readline() == "writing\\n"
        child.send_signal(signal.SIGKILL)
        child.wait()
        if not started:
            report("the writer failed before writing (no kill)")
        else:
            same = np.array_equal(load_result(path).K, arrays["K"])
            report("the previous file loads intact" if same else "loads, but K is not the previous one")
    """)),
    ("Riccati checkpoint of `random_index2(40, 8, seed=1)` offered to seed=2", _s("""
        ck = tmp("radi.npz")
        synthetic.random_index2(40, 8, seed=1).lqr(method="radi", maxiter=2, factor=False, checkpoint=ck,
                                                   on_failure="warn")
        h = synthetic.random_index2(40, 8, seed=2).lqr(method="radi", factor=False, checkpoint=ck).history
        report(f"returned, K0 from {h.K0_source}, certified residual {h.certified_residual:.1e}")
    """)),
    ("simulation checkpoint written at Re 100 resumed at Re 300", _s("""
        ck = tmp("sim.npz")
        sim(model(100), T=0.1, dt=0.01, checkpoint=ck, checkpoint_every=5)
        m = model(300)
        resumed = sim(m, T=0.2, dt=0.01, checkpoint=ck, checkpoint_every=5)
        fresh = sim(m, T=0.2, dt=0.01)
        report(f"resumed, final y {100 * rel(resumed.y[-1], fresh.y[-1]):.2g} % off a fresh run")
    """)),
    ("no-feedback simulation checkpoint resumed by a run with K", _s("""
        ck, m = tmp("sim.npz"), model(300)
        K = np.zeros((m.sys.ninputs, m.free.size)) + 1e-3
        sim(m, T=0.1, dt=0.01, checkpoint=ck, checkpoint_every=5)
        resumed = sim(m, K, T=0.2, dt=0.01, checkpoint=ck, checkpoint_every=5)
        fresh = sim(m, K, T=0.2, dt=0.01)
        report(f"resumed, final y {100 * rel(resumed.y[-1], fresh.y[-1]):.2g} % off a fresh run")
    """)),
    ("a text file as checkpoint: Riccati run (`radi`) and `simulate`", _s("""
        ck = write("ck.npz", "not a checkpoint\\n")
        def named(fn):
            out = attempt(fn)
            return f"{out} [{'names' if str(ck) in out or ck.name in out else 'does not name'} the file]"
        a = named(lambda: synthetic.random_index2(40, 8, seed=1).lqr(method="radi", factor=False, checkpoint=ck))
        b = named(lambda: sim(model(300), T=0.1, dt=0.01, checkpoint=ck))
        report(f"lqr: {a}; simulate: {b}")
    """)),
    ("`simulate(level 0, Re 300, T=5, dt=0.25)`: warning, `meta['steps_per_period']`", _s("""
        m = model(300)
        w, out = warned(lambda: sim(m, T=5, dt=0.25))
        spp = out if isinstance(out, str) else out.meta.get("steps_per_period")
        report(f"{w}; " + (f"steps_per_period = {spp:.3g}" if isinstance(spp, float) else
                           f"steps_per_period = {spp}" if spp is None else spp))
    """)),
    ("`simulate(model, T=0.004, dt=0.01)`", _s("""
        r = sim(model(300), T=0.004, dt=0.01)
        report(f"t[-1] = {r.t[-1]:.3g}, meta T = {r.meta['T']}")
    """)),
    ("`simulate(model, T=0.015, dt=0.01)`", _s("""
        r = sim(model(300), T=0.015, dt=0.01)
        report(f"t[-1] = {r.t[-1]:.3g}, meta T = {r.meta['T']}")
    """)),
    ("`.geo` file starting `SystemCall \"touch <marker>\";`: `mesh_from_gmsh`", _s("""
        marker = tmp("ran")
        p = write("g.geo", f'SystemCall "touch {marker}";\\n' + SQUARE)
        out = attempt(lambda: f"{mesh(p).mesh.nelements} triangles")
        report(f"{'ran: marker created' if marker.exists() else 'marker not created'}; {out}")
    """)),
    ("HOME with `fltk.prefs` and `.gmsh-options` (`MeshSizeMax = 0.01`): `mesh_from_gmsh` of the square", _s("""
        home = Path(tempfile.mkdtemp())
        prefs = home / ".fltk" / "fltk.org" / "fltk.prefs"
        prefs.parent.mkdir(parents=True)
        prefs.write_text("; mine")
        (home / ".gmsh-options").write_text("Mesh.MeshSizeMax = 0.01;\\n")
        os.environ["HOME"] = str(home)
        n = mesh(write("g.geo", SQUARE)).mesh.nelements
        report(f"prefs {'untouched' if prefs.read_text() == '; mine' else 'rewritten'}, {n} triangles")
    """)),
    ("`von_karman(level=0, Re='300')`", _s("""
        m = dl.von_karman(level=0, Re="300")
        report(f"built, Re = {m.Re!r}" if hasattr(m, "Re") else "built")
    """)),
    ("`cylinder(level=0, Re='abc')`", _s("""
        m = dl.cylinder(level=0, Re="abc")
        report(f"built, Re = {m.Re!r}" if hasattr(m, "Re") else "built")
    """)),
    ("`simulate(model, T=0.1, dt='0.01')`", _s("""
        r = sim(model(300), T=0.1, dt="0.01")
        report(f"ran, t[-1] = {r.t[-1]:.3g}, {len(r.t)} records")
    """)),
    ("`simulate(model, T=1, dt=0.01, checkpoint=ck, checkpoint_every=0)`", _s("""
        ck = tmp("sim.npz")
        r = sim(model(300), T=1, dt=0.01, checkpoint=ck, checkpoint_every=0)
        report(f"ran, t[-1] = {r.t[-1]:.3g}, checkpoint {'written' if ck.exists() else 'not written'}")
    """)),
    ("`simulate(model, K)` with a NaN in K", _s("""
        m = model(300)
        K = np.zeros((m.sys.ninputs, m.free.size))
        K[0, 0] = np.nan
        r = sim(m, K, T=0.1, dt=0.01)
        report(f"ran, final y finite: {bool(np.all(np.isfinite(r.y[-1])))}")
    """)),
    ("`simulate(model, z0=...)` with a NaN in z0", _s("""
        m = model(300)
        z0 = np.zeros(m.free.size)
        z0[0] = np.nan
        r = sim(m, z0=z0, T=0.1, dt=0.01)
        report(f"ran, final y finite: {bool(np.all(np.isfinite(r.y[-1])))}")
    """)),
    ("`DescriptorSystem(..., memory_budget=float('inf'))`, then `lqr()`", _s("""
        s = small()
        s = dl.DescriptorSystem(s.M, s.A, s.G, s.B, s.C, memory_budget=float("inf"))
        report(f"built; lqr converged: {s.lqr().history.converged}")
    """)),
    ("`DescriptorSystem(..., memory_budget=True)`, then `lqr()`", _s("""
        s = small()
        s = dl.DescriptorSystem(s.M, s.A, s.G, s.B, s.C, memory_budget=True)
        report(f"built; lqr converged: {s.lqr().history.converged}")
    """)),
    ("`lyap(sys, sys.B)` of an unstable `random_ode(30, (0.5,), seed=0)`", _s("""
        s = synthetic.random_ode(30, (0.5,), seed=0)
        S = dl.lyap(s, s.B)
        cert = getattr(S, "certificate", None)
        report(f"returned Z {S.Z.shape}, finite: {bool(np.all(np.isfinite(S.Z)))}"
               + (f", certified residual {cert.residual:.1e}" if hasattr(cert, "residual") else ""))
    """)),
    ("`sys.eigs(k=2, sigma=float('nan'))`", _s("""
        out = small().eigs(k=2, sigma=float("nan"))
        vals = out[0] if isinstance(out, tuple) else out
        report(f"returned {np.round(np.asarray(vals), 3).tolist()}")
    """)),
    ("`sys.lqr(lam=1e300)` of `random_ode(12, unstable=[0.3])`", _s("""
        res = small().lqr(lam=1e300)
        h = res.history
        report(f"returned, converged {h.converged}, residual {h.certified_residual}, "
               f"K finite: {bool(np.all(np.isfinite(res.K)))}")
    """)),
    ("zero state weight: `sys.lqr(np.zeros((12, 12)), method='radi')`", _s("""
        res = small().lqr(np.zeros((12, 12)), method="radi")
        report(f"returned, converged {res.history.converged}, max Re E {np.max(np.real(res.E)):.2g}")
    """)),
    ("zero state weight: `sys.lqr(np.zeros((12, 12)), method='dense')`", _s("""
        res = small().lqr(np.zeros((12, 12)), method="dense")
        report(f"returned, converged {res.history.converged}, max Re E {np.max(np.real(res.E)):.2g}")
    """)),
    ("`load_npz` of a `.npy` file", _s("""
        p = tmp("K.npy")
        np.save(p, np.ones((2, 12)))
        report(f"loaded {load_npz(p)!r}")
    """)),
    ("`lqe(sys, QN, RN)` with RN 4 × 4 for 3 outputs", _s("""
        L, P, E = dl.lqe(small(), np.eye(2), np.eye(4))
        report(f"returned L {np.shape(L)}")
    """)),
    ("the first half of a `.msh` file: `mesh_from_gmsh`", _s("""
        import gmsh
        geo, msh = write("g.geo", SQUARE), tmp("g.msh")
        gmsh.initialize(readConfigFiles=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(geo))
        gmsh.model.mesh.generate(2)
        gmsh.write(str(msh))
        gmsh.finalize()
        text = msh.read_text()
        half = write("half.msh", text[: len(text) // 2])
        report(f"meshed, {mesh(half).mesh.nelements} triangles (the whole file has more)")
    """)),
    ("sweep file whose 'ok' row lost its 'history': `run_sweep` again", _s("""
        from descriptorlqr.sweep import SweepGrid, run_sweep
        path = tmp("sweep.json")
        run_sweep(SweepGrid(levels=[0], re=[60]), path, progress=False)
        data = json.loads(path.read_text())
        for row in data["rows"].values():
            row.pop("history", None)
        path.write_text(json.dumps(data))
        r = run_sweep(SweepGrid(levels=[0], re=[60]), path, progress=False)
        report(f"ran {len(r.ran)}, kept {len(r.kept)}; rows with a history: "
               f"{sum('history' in row for row in r.rows.values())} of {len(r.rows)}")
    """)),
    ("`descriptorlqr --foo` (`cli.main(['--foo'])`)", _s("""
        import contextlib, io
        from descriptorlqr.cli import main
        buf = io.StringIO()
        with contextlib.redirect_stderr(buf):
            try:
                code = main(["--foo"])
            except SystemExit as exc:
                code = exc.code
        lines = buf.getvalue().strip().splitlines() or ["(nothing on stderr)"]
        report(f"exit {code}: {lines[-1][:110]}")
    """)),
]


def main() -> int:
    args = comparison_arguments(__doc__, "out/files_cases/table")
    here = Path(__file__).resolve().parents[1]
    before = "baseline"
    if args.baseline_tree:
        commit = subprocess.run(["git", "-C", str(args.baseline_tree), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True).stdout.strip()
        before = f"before ({commit})" if commit else "before"
    rows, lines = [], [f"| case | {before} | now |", "|---|---|---|"]

    def cell(row):
        if row is None:
            return "–"
        return (row["result"] if row.get("ok") else row["error"]).replace("|", "\\|")

    for case, snippet in CASES:
        now = run_in_tree(here, SETUP, snippet)
        base = run_in_tree(args.baseline_tree, SETUP, snippet) if args.baseline_tree else None
        rows.append({"case": case, "snippet": snippet, "now": now, "baseline": base})
        lines.append(f"| {case.replace('|', chr(92) + '|')} | {cell(base)} | {cell(now)} |")
    write_results(args.out, rows, "\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
