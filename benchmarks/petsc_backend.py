"""The PETSc/MUMPS backend against PARDISO: the same K (issue 18, item 3) and how it scales (item 4).

Run in the MPI environment (``make mpi-env``); the script starts its own ``mpirun``::

    .venv-mpi/bin/python benchmarks/petsc_backend.py agree --levels 1 4 --re 500
    .venv-mpi/bin/python benchmarks/petsc_backend.py scale --levels 4 5 6 --re 500

Each model is built once (one process, timed) and stored as ``out/benchmarks/petsc/model_L<l>_re<Re>.npz``;
every run loads it, so the ranks of ``mpirun`` do not each repeat the steady Newton solve.

``agree``
    For each level and method, the LQR (λ 1, residual 1e-10) with PARDISO in one process, then
    with ``backend='petsc'`` on 1 and 2 ranks: ``‖K − K_pardiso‖_F / ‖K_pardiso‖_F``, the six
    eigenvalues of the open-loop pencil nearest 0, the time, the per-phase times and the peak
    RSS of every rank.
``scale``
    The kernel the solvers repeat, per level: the factorisation at ``q = 0`` (what
    ``factor_cost`` sizes the cache by), the factorisation and first solve at a complex shift,
    and the mean of five further 9-column solves there; the factor memory (PARDISO's
    ``memory``, MUMPS's ``INFOG(29)`` entries) and the peak RSS of every rank.  An LQR run costs
    ``steps × solve + factorisations × factorisation`` plus its dense work; with the step and
    factorisation counts of the PARDISO runs this projects the LQR on each backend.

``scale3d``
    The same factorisation and solves for a 3D Taylor–Hood saddle-point matrix (Oseen-like:
    ``[[A + M, G], [Gᵀ, 0]]`` with the viscous ``A`` of Re 100 on the unit cube, no-slip walls,
    one pressure fixed) on ``N³`` cubes split into tetrahedra, ``--cubes N ...``: the measured
    growth of factor memory and time in 3D for the projection to 10⁶ unknowns (real shift only;
    the 2D runs give the cost of a complex one).

``project``
    From the JSON of ``scale`` and ``scale3d`` (no new runs): power laws ``c · n_v^e`` fitted
    through the two finest measured sizes of each quantity (complex factorisation time and
    memory, 9-column solve time), extrapolated to level 7 (``n_v`` growing by the ratio of
    levels 5 and 6) and to a 3D problem of 10⁶ velocity unknowns, and an LQR priced with the
    operation counts of the level-6 PARDISO RADI run of ``docs/benchmarks.md``.

Results: ``out/benchmarks/petsc_<mode>.json`` and a Markdown table beside it, with the machine
speed of ``benchmarks/lqr_levels.py`` measured before the runs.  One BLAS thread per rank under
``mpirun`` (as ``make test-mpi``); PARDISO and the 1-rank PETSc runs get the machine's threads.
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

OUT = Path("out/benchmarks/petsc")
#: The environment of a rank under ``mpirun`` (the Makefile's MPIRUN says why one BLAS thread).
MPI_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "OMPI_MCA_rmaps_base_oversubscribe": "1"}
#: The complex shift of the kernel: a Penzl shift of the level-4 runs, where PARDISO once needed refinement.
KERNEL_SHIFT = -1.68 + 3.67j
KERNEL_COLUMNS = 9
KERNEL_REPEATS = 5


def _model_path(level: int, Re: float) -> Path:
    return OUT / f"model_L{level}_re{Re:g}.npz"


def _peak_rss_per_rank() -> list[int]:
    """Peak resident set size of every rank, in bytes (``ru_maxrss``), gathered to all."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    from descriptorlqr.linalg.petsc import petsc_ranks

    if petsc_ranks() == 1:
        return [own]
    from mpi4py import MPI

    return MPI.COMM_WORLD.allgather(own)


def _rank() -> int:
    if "OMPI_COMM_WORLD_RANK" in os.environ:
        return int(os.environ["OMPI_COMM_WORLD_RANK"])
    return 0


def _blas_library() -> str:
    """The BLAS shared library that MUMPS (through PETSc) resolved, from this process's maps."""
    with open("/proc/self/maps") as fh:
        names = {line.split()[-1] for line in fh if "libblas" in line or "openblas" in line.lower()}
    return ", ".join(sorted(n for n in names if "site-packages" not in n)) or "none loaded"


def build_model(level: int, Re: float) -> dict:
    """Build the von Kármán model of ``level`` at ``Re`` and store its matrices (child process)."""
    from descriptorlqr import von_karman
    from descriptorlqr.io import save_npz

    t0 = time.perf_counter()
    model = von_karman(level=level, Re=Re)
    seconds = time.perf_counter() - t0
    save_npz(model.sys, _model_path(level, Re))
    return {"level": level, "Re": Re, "n_v": model.sys.n_v, "n_p": model.sys.n_p, "model_seconds": seconds,
            "peak_rss": _peak_rss_per_rank()[0]}


def _load(level: int, Re: float, backend: str):
    from descriptorlqr.io import load_npz

    return load_npz(_model_path(level, Re), backend=backend)


#: Methods of this benchmark beyond ``lqr_levels.METHODS``: ``<method>-nofactor`` runs
#: ``<method>`` with ``factor=False`` (no low-rank factor held; the certificate sketches the
#: residual instead).  Under ``mpirun`` every rank holds the low-rank work, and on level 4 the
#: 2-rank inexact Newton run with the factor did not fit 24 GiB.  The iteration and its K are
#: the same, so such a row is compared with the PARDISO run of ``<method>``.
NOFACTOR = "-nofactor"


def _method(method: str) -> tuple[str, dict]:
    from lqr_levels import METHODS

    if method.endswith(NOFACTOR):
        name, options = METHODS[method.removesuffix(NOFACTOR)]
        return name, {**options, "factor": False}
    return METHODS[method]


def run_lqr(level: int, Re: float, method: str, backend: str) -> dict:
    """One LQR run and the open-loop eigenvalues near 0; stores K and the eigenvalues (rank 0)."""
    system = _load(level, Re, backend)
    name, options = _method(method)
    t0 = time.perf_counter()
    res = system.lqr(lam=1.0, tol=1e-10, method=name, progress=False, **options)
    seconds = time.perf_counter() - t0
    t0 = time.perf_counter()
    eigs = system.eigs(k=6, sigma=0.0)
    eig_seconds = time.perf_counter() - t0
    h = res.history
    tag = f"L{level}_re{Re:g}_{method}_{backend}{_ranks_tag()}"
    if _rank() == 0:
        np.save(OUT / f"K_{tag}.npy", res.K)
        np.save(OUT / f"eigs_{tag}.npy", eigs)
    return {"lqr_seconds": seconds, "eigs_seconds": eig_seconds, "phases": h.timings,
            "steps": [s.get("adi_steps") for s in h.steps],  # one entry (RADI) or one per Newton step
            "certified_residual": h.certified_residual, "converged": h.converged,
            "closed_loop_max_real": float(res.E.real.max()), "solver": h.solver, "tag": tag,
            "peak_rss": _peak_rss_per_rank()}


def _ranks_tag() -> str:
    from descriptorlqr.linalg.petsc import petsc_ranks

    return f"_{petsc_ranks()}ranks" if "OMPI_COMM_WORLD_SIZE" in os.environ else ""


def run_kernel(level: int, Re: float, backend: str) -> dict:
    """Factorisations at 0 and at :data:`KERNEL_SHIFT`, then repeated 9-column solves there."""
    system = _load(level, Re, backend)
    op = system.operator
    rhs = np.random.default_rng(0).standard_normal((op.n, KERNEL_COLUMNS))
    t0 = time.perf_counter()
    cost = op.factor_cost()
    real_factor = time.perf_counter() - t0
    op.clear()  # the complex factorisation alone in the cache: its bytes are the cache's peak from here
    op.stats.peak_bytes = 0
    t0 = time.perf_counter()
    op.solve(KERNEL_SHIFT, rhs)
    complex_factor = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(KERNEL_REPEATS):
        op.solve(KERNEL_SHIFT, rhs)
    solve = (time.perf_counter() - t0) / KERNEL_REPEATS
    return {"real_factor_seconds": real_factor, "complex_factor_and_solve_seconds": complex_factor,
            "solve_seconds": solve, "real_factor_bytes": cost.factor_bytes, "shared_bytes": cost.shared_bytes,
            "stats": op.stats.as_dict(), "blas": _blas_library(), "peak_rss": _peak_rss_per_rank()}


def saddle_matrix_3d(cubes: int, Re: float = 100.0):
    """The 3D Taylor–Hood matrix ``[[A + M, G], [Gᵀ, 0]]`` on ``cubes³`` cubes (free velocities, one pressure fixed)."""
    import scipy.sparse as sp
    from skfem import Basis, BilinearForm, ElementTetP1, ElementTetP2, ElementVector, MeshTet, asm
    from skfem.helpers import ddot, div, dot, grad

    line = np.linspace(0.0, 1.0, cubes + 1)
    mesh = MeshTet.init_tensor(line, line, line)
    velocity = Basis(mesh, ElementVector(ElementTetP2()))
    pressure = velocity.with_element(ElementTetP1())

    @BilinearForm
    def shifted_viscous(u, v, w):
        return ddot(grad(u), grad(v)) / Re + dot(u, v)

    @BilinearForm
    def divergence(u, q, w):
        return div(u) * q

    free = velocity.complement_dofs(velocity.get_dofs())
    A = asm(shifted_viscous, velocity)[free][:, free]
    G = -asm(divergence, velocity, pressure)[1:, free].T  # pressure dof 0 fixed
    return sp.bmat([[A, G], [G.T, None]], format="csr"), free.size


def run_kernel_3d(cubes: int, backend: str) -> dict:
    """Factorise the 3D saddle-point matrix of ``cubes³`` cubes and time 9-column solves."""
    from descriptorlqr.linalg.backends import factorize

    t0 = time.perf_counter()
    S, n_v = saddle_matrix_3d(cubes)
    assembly = time.perf_counter() - t0
    rhs = np.random.default_rng(0).standard_normal((S.shape[0], KERNEL_COLUMNS))
    t0 = time.perf_counter()
    fac = factorize(S, backend)
    factor = time.perf_counter() - t0
    fac.solve(rhs)
    t0 = time.perf_counter()
    for _ in range(KERNEL_REPEATS):
        x = fac.solve(rhs)
    solve = (time.perf_counter() - t0) / KERNEL_REPEATS
    residual = float(np.linalg.norm(S @ x - rhs) / np.linalg.norm(rhs))
    return {"n_v": n_v, "n": S.shape[0], "nnz": S.nnz, "assembly_seconds": assembly, "real_factor_seconds": factor,
            "solve_seconds": solve, "real_factor_bytes": fac.nbytes, "residual": residual, "blas": _blas_library(),
            "peak_rss": _peak_rss_per_rank()}


def _child(args) -> int:
    """The ``--child`` entry: one job, its row as JSON to ``args.row`` (rank 0)."""
    sys.path.insert(0, str(Path(__file__).parent))
    if args.job == "build":
        row = build_model(args.level, args.re)
    elif args.job == "lqr":
        row = run_lqr(args.level, args.re, args.method, args.backend)
    elif args.job == "kernel3d":
        row = run_kernel_3d(args.level, args.backend)  # --level carries the cubes per side
    else:
        row = run_kernel(args.level, args.re, args.backend)
    if _rank() == 0:
        Path(args.row).write_text(json.dumps(row, default=float))
    return 0


def _launch(job: str, level: int, Re: float, backend: str, ranks: int, method: str = "") -> dict:
    """Run one job in a fresh process (under ``mpirun -n ranks`` for PETSc) and return its row."""
    row_file = OUT / f"row_{job}_{os.getpid()}.json"
    cmd = [sys.executable, __file__, "--child", "--job", job, "--level", str(level), "--re", str(Re),
           "--backend", backend, "--method", method or "radi", "--row", str(row_file)]
    env = dict(os.environ)
    if backend == "petsc":
        cmd = ["mpirun", "-n", str(ranks), *cmd]
        if ranks > 1:
            env.update(MPI_ENV)
        else:
            env.update({k: v for k, v in MPI_ENV.items() if k.startswith("OMPI")})
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0 or not row_file.exists():
        tail = (proc.stdout + proc.stderr).strip().splitlines()[-15:]
        return {"error": f"exit {proc.returncode}", "output": tail, "wall_seconds": wall}
    row = json.loads(row_file.read_text())
    row_file.unlink()
    row["wall_seconds"] = wall
    return row


def _ensure_model(level: int, Re: float, models: dict) -> None:
    """Build the model unless its file exists (then its size is read from the file)."""
    key = f"{level}/{Re:g}"
    path = _model_path(level, Re)
    if path.exists():
        with np.load(path) as f:
            models.setdefault(key, {"level": level, "Re": Re, "n_v": int(f["M_shape"][0]), "file": str(path)})
        return
    print(f"building level {level}, Re {Re:g} ...", flush=True)
    models[key] = _launch("build", level, Re, "pardiso", 1)
    print(f"  n_v {models[key].get('n_v')}, {models[key].get('model_seconds', float('nan')):.0f} s", flush=True)


def _relative_k_difference(tag: str, reference: str) -> float:
    K, K_ref = np.load(OUT / f"K_{tag}.npy"), np.load(OUT / f"K_{reference}.npy")
    return float(np.linalg.norm(K - K_ref) / np.linalg.norm(K_ref))


def _eigenvalue_difference(tag: str, reference: str) -> float:
    """Largest relative distance of an eigenvalue of ``tag`` to the reference set (closed under conjugation)."""
    z, ref = np.load(OUT / f"eigs_{tag}.npy"), np.load(OUT / f"eigs_{reference}.npy")
    ref = np.concatenate([ref, ref.conj()])
    return float(max(np.abs(ref - w).min() / max(1.0, abs(w)) for w in z))


def _gib(b) -> str:
    return f"{b / 2**30:.2f}"


def _keep(args, record: dict, row: dict, summary) -> None:
    """Print ``summary(row)`` (or the failure), add the row to the record and write the files."""
    print(f"  failed: {row['error']}: {row['output'][-3:]}" if "error" in row else summary(row), flush=True)
    record.setdefault("rows", []).append(row)
    _write(args, record)


def agree(args, record: dict) -> None:
    for level in args.levels:
        _ensure_model(level, args.re, record.setdefault("models", {}))
        for method in args.methods:
            reference = (None if "pardiso" in args.backends
                         else f"L{level}_re{args.re:g}_{method.removesuffix(NOFACTOR)}_pardiso")
            for backend, ranks in [("pardiso", 1)] * ("pardiso" in args.backends) + [("petsc", r) for r in args.ranks]:
                print(f"level {level} {method} {backend} ranks {ranks} ...", flush=True)
                row = {"level": level, "Re": args.re, "method": method, "backend": backend, "ranks": ranks,
                       **_launch("lqr", level, args.re, backend, ranks, method)}
                if "error" not in row:
                    if reference is None:
                        reference = row["tag"]
                    row["K_difference"] = _relative_k_difference(row["tag"], reference)
                    row["eig_difference"] = _eigenvalue_difference(row["tag"], reference)
                _keep(args, record, row, lambda r: (
                    f"  {r['lqr_seconds']:.1f} s, residual {r['certified_residual']:.1e}, dK {r['K_difference']:.1e}, "
                    f"deig {r['eig_difference']:.1e}, peak {[_gib(b) for b in r['peak_rss']]} GiB"))


def scale(args, record: dict) -> None:
    for level in args.levels:
        _ensure_model(level, args.re, record.setdefault("models", {}))
        for backend, ranks in [("pardiso", 1)] + [("petsc", r) for r in args.ranks]:
            print(f"level {level} kernel {backend} ranks {ranks} ...", flush=True)
            row = {"level": level, "Re": args.re, "backend": backend, "ranks": ranks,
                   **_launch("kernel", level, args.re, backend, ranks)}
            _keep(args, record, row, lambda r: (
                f"  factor(0) {r['real_factor_seconds']:.2f} s {_gib(r['real_factor_bytes'])} GiB, factor(q)+solve "
                f"{r['complex_factor_and_solve_seconds']:.2f} s, solve {r['solve_seconds'] * 1e3:.0f} ms, "
                f"peak {[_gib(b) for b in r['peak_rss']]} GiB, BLAS {r['blas']}"))


def scale3d(args, record: dict) -> None:
    for cubes in args.cubes:
        for backend, ranks in [("pardiso", 1)] + [("petsc", r) for r in args.ranks]:
            print(f"3D, {cubes}^3 cubes, {backend} ranks {ranks} ...", flush=True)
            row = {"cubes": cubes, "backend": backend, "ranks": ranks,
                   **_launch("kernel3d", cubes, 100.0, backend, ranks)}
            _keep(args, record, row, lambda r: (
                f"  n {r['n']} (n_v {r['n_v']}), factor {r['real_factor_seconds']:.2f} s "
                f"{_gib(r['real_factor_bytes'])} GiB, solve {r['solve_seconds'] * 1e3:.0f} ms, "
                f"residual {r['residual']:.1e}, peak {[_gib(b) for b in r['peak_rss']]} GiB"))


#: The level-6 RADI run (Re 500, PARDISO, docs/benchmarks.md, 2026-12-12): 667 steps on 9 shifts,
#: 15 factorisations, 360 s of solves and 193 s of other work (eigenvalue searches, dense algebra).
LEVEL6_RADI = {"solve_seconds": 360.0, "factorizations": 15, "other_seconds": 193.0, "shifts": 9}
#: Memory a rank of a 24 GiB node may use for its share, leaving room for the system.
NODE_GIB = 20.0


def _power_law(x, y):
    """``(c, e)`` of ``y = c x^e`` through the last two points."""
    e = np.log(y[-1] / y[-2]) / np.log(x[-1] / x[-2])
    return y[-1] / x[-1] ** e, e


def _complex_bytes(row: dict) -> float:
    """Bytes of the complex factorisation of a kernel row (the peak of the cache that held only it)."""
    return row["stats"]["peak_cache_bytes"]


def project(args, record: dict) -> None:
    """Extrapolate the measured kernels to level 7 and to a 3D problem of 10⁶ velocity unknowns."""
    scale2d = json.loads(Path("out/benchmarks/petsc_scale.json").read_text())
    models = scale2d["models"]
    out = record.setdefault("projection", {})
    for backend, ranks in [("pardiso", 1), ("petsc", 1), ("petsc", 2)]:
        rows = sorted((r for r in scale2d["rows"] if r["backend"] == backend and r["ranks"] == ranks
                       and "error" not in r), key=lambda r: r["level"])
        if len(rows) < 2:
            continue
        n = np.array([models[f"{r['level']}/{r['Re']:g}"]["n_v"] for r in rows], float)
        growth = n[-1] / n[-2]
        n7 = n[-1] * growth
        fits = {name: _power_law(n, np.array([f(r) for r in rows], float)) for name, f in (
            ("factor_seconds", lambda r: r["complex_factor_and_solve_seconds"]),
            ("solve_seconds", lambda r: r["solve_seconds"]),
            ("factor_bytes", _complex_bytes),
            ("rank_peak_bytes", lambda r: max(r["peak_rss"])))}
        at = {k: c * n7 ** e for k, (c, e) in fits.items()}
        level6 = rows[-1]
        solves = LEVEL6_RADI["solve_seconds"] / level6["solve_seconds"] if backend == "pardiso" else None
        out[f"{backend}/{ranks}"] = {"levels": [r["level"] for r in rows], "n_v": n.tolist(), "n_v_level7": n7,
                                     "exponents": {k: e for k, (c, e) in fits.items()}, "level7": at,
                                     "level6_solve_equivalents": solves}
    if "pardiso/1" in out:
        counts = out["pardiso/1"]["level6_solve_equivalents"]
        for p in out.values():
            at = p["level7"]
            p["level7_lqr_seconds"] = (counts * at["solve_seconds"]
                                       + LEVEL6_RADI["factorizations"] * at["factor_seconds"]
                                       + LEVEL6_RADI["other_seconds"] * p["n_v_level7"] / p["n_v"][-1])
            p["level7_cache_bytes_9_shifts"] = LEVEL6_RADI["shifts"] * at["factor_bytes"]
    path3d = Path("out/benchmarks/petsc_scale3d.json")
    if path3d.exists():
        scale3d = json.loads(path3d.read_text())
        for backend, ranks in [("pardiso", 1), ("petsc", 1), ("petsc", 2)]:
            rows = sorted((r for r in scale3d["rows"] if r["backend"] == backend and r["ranks"] == ranks
                           and "error" not in r), key=lambda r: r["n_v"])
            if len(rows) < 2:
                continue
            n = np.array([r["n_v"] for r in rows], float)
            fits = {name: _power_law(n, np.array([r[name] for r in rows], float))
                    for name in ("real_factor_seconds", "real_factor_bytes", "solve_seconds")}
            out[f"3d/{backend}/{ranks}"] = {"n_v": n.tolist(), "exponents": {k: e for k, (c, e) in fits.items()},
                                            "at_1e6": {k: c * 1e6 ** e for k, (c, e) in fits.items()}}


def _projection_markdown(record: dict) -> list[str]:
    lines = ["| case | backend | ranks | n_v | exponents (factor time, solve time, factor memory) | "
             "factorisation | 9-column solve | one factorisation | LQR (level-6 counts) | 9-shift cache |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for key, p in record.get("projection", {}).items():
        if key.startswith("3d/"):
            _, backend, ranks = key.split("/")
            e, at = p["exponents"], p["at_1e6"]
            lines.append(f"| 3D (fit {int(p['n_v'][-2])}–{int(p['n_v'][-1])}) | {backend} | {ranks} | 1 000 000 | "
                         f"{e['real_factor_seconds']:.2f}, {e['solve_seconds']:.2f}, {e['real_factor_bytes']:.2f} | "
                         f"{at['real_factor_seconds'] / 3600:.2f} h (real) | {at['solve_seconds']:.1f} s | "
                         f"{at['real_factor_bytes'] / 2**30:.0f} GiB (real) | | |")
            continue
        backend, ranks = key.split("/")
        e, at = p["exponents"], p["level7"]
        lines.append(f"| level 7 (fit levels {p['levels'][-2]}–{p['levels'][-1]}) | {backend} | {ranks} | "
                     f"{p['n_v_level7']:.0f} | {e['factor_seconds']:.2f}, {e['solve_seconds']:.2f}, "
                     f"{e['factor_bytes']:.2f} | {at['factor_seconds']:.0f} s | {at['solve_seconds']:.2f} s | "
                     f"{at['factor_bytes'] / 2**30:.1f} GiB | {p.get('level7_lqr_seconds', np.nan) / 3600:.1f} h | "
                     f"{p.get('level7_cache_bytes_9_shifts', np.nan) / 2**30:.0f} GiB |")
    return lines


def _markdown(mode: str, record: dict) -> str:
    models = record.get("models", {})
    lines = [f"machine: {record['machine']}", ""]
    if mode == "agree":
        lines += ["| level | n_v | Re | method | backend | ranks | LQR [s] | steps | residual | "
                  "‖K − K_pardiso‖/‖K_pardiso‖ | eigenvalues | peak RSS per rank [GiB] |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in record["rows"]:
            n_v = models.get(f"{r['level']}/{r['Re']:g}", {}).get("n_v", "")
            if "error" in r:
                lines.append(f"| {r['level']} | {n_v} | {r['Re']:g} | {r['method']} | {r['backend']} | {r['ranks']} "
                             f"| failed: {r['error']} | | | | | |")
                continue
            steps = sum(s or 0 for s in r["steps"])
            lines.append(f"| {r['level']} | {n_v} | {r['Re']:g} | {r['method']} | {r['backend']} | {r['ranks']} | "
                         f"{r['lqr_seconds']:.1f} | {steps} | {r['certified_residual']:.1e} | "
                         f"{r['K_difference']:.1e} | {r['eig_difference']:.1e} | "
                         f"{', '.join(_gib(b) for b in r['peak_rss'])} |")
    elif mode == "project":
        lines += _projection_markdown(record)
    elif mode == "scale3d":
        lines += ["| cubes | n_v | n | backend | ranks | factor [s] | factor memory [GiB] | 9-column solve [ms] | "
                  "peak RSS per rank [GiB] |", "|---|---|---|---|---|---|---|---|---|"]
        for r in record["rows"]:
            if "error" in r:
                lines.append(f"| {r['cubes']} | | | {r['backend']} | {r['ranks']} | failed: {r['error']} | | | |")
                continue
            lines.append(f"| {r['cubes']} | {r['n_v']} | {r['n']} | {r['backend']} | {r['ranks']} | "
                         f"{r['real_factor_seconds']:.2f} | {_gib(r['real_factor_bytes'])} | "
                         f"{r['solve_seconds'] * 1e3:.0f} | {', '.join(_gib(b) for b in r['peak_rss'])} |")
    else:
        lines += ["| level | n_v | backend | ranks | factor q=0 [s] | its memory [GiB] | factor q∈ℂ + solve [s] | "
                  "its memory [GiB] | 9-column solve [ms] | peak RSS per rank [GiB] |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for r in record["rows"]:
            n_v = models.get(f"{r['level']}/{r['Re']:g}", {}).get("n_v", "")
            if "error" in r:
                lines.append(f"| {r['level']} | {n_v} | {r['backend']} | {r['ranks']} | failed: {r['error']} |"
                             + " |" * 5)
                continue
            lines.append(f"| {r['level']} | {n_v} | {r['backend']} | {r['ranks']} | {r['real_factor_seconds']:.2f} | "
                         f"{_gib(r['real_factor_bytes'])} | {r['complex_factor_and_solve_seconds']:.2f} | "
                         f"{_gib(_complex_bytes(r))} | "
                         f"{r['solve_seconds'] * 1e3:.0f} | {', '.join(_gib(b) for b in r['peak_rss'])} |")
    return "\n".join(lines) + "\n"


def _write(args, record: dict) -> None:
    stem = Path("out/benchmarks") / f"petsc_{args.mode}"
    stem.with_suffix(".json").write_text(json.dumps(record, indent=2, default=float))
    stem.with_suffix(".md").write_text(_markdown(args.mode, record))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mode", nargs="?", choices=["agree", "scale", "scale3d", "project"])
    ap.add_argument("--levels", type=int, nargs="+", default=[1, 4])
    ap.add_argument("--re", type=float, default=500.0)
    ap.add_argument("--methods", nargs="+", default=["radi", "inexact-newton"])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--backends", nargs="+", default=["pardiso", "petsc"], choices=["pardiso", "petsc"],
                    help="agree: without pardiso, compare with the K of an earlier PARDISO run")
    ap.add_argument("--cubes", type=int, nargs="+", default=[6, 9, 12, 15], help="scale3d: cubes per side")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--job", choices=["build", "lqr", "kernel", "kernel3d"], help=argparse.SUPPRESS)
    ap.add_argument("--level", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--backend", default="pardiso", help=argparse.SUPPRESS)
    ap.add_argument("--method", default="radi", help=argparse.SUPPRESS)
    ap.add_argument("--row", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return _child(args)
    if args.mode is None:
        ap.error("say agree or scale")
    sys.path.insert(0, str(Path(__file__).parent))
    from lqr_levels import machine_speed, provenance

    OUT.mkdir(parents=True, exist_ok=True)
    record = {"mode": args.mode, "argv": sys.argv[1:], "machine": machine_speed(), **provenance()}
    {"agree": agree, "scale": scale, "scale3d": scale3d, "project": project}[args.mode](args, record)
    record["machine_after"] = machine_speed()
    _write(args, record)
    print(_markdown(args.mode, record))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
