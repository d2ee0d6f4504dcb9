"""The ``descriptorlqr`` command: ``demo``, ``lqr``, ``simulate``, ``eigs``, ``sweep``.

Every command writes into its ``--out`` folder (default ``out/<command>/``) and says what it wrote;
``descriptorlqr COMMAND -h`` describes each with examples.
"""

from __future__ import annotations

import argparse
import logging
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

from ._version import __version__
from .choices import ADI_TOLERANCES, BACKENDS, DEFAULT_SHIFTS, METHODS, SHIFT_STRATEGIES
from .flows.catalog import MODELS
from .flows.schemes import DEFAULT_STEP, SCHEMES

__all__ = ["main"]


def _model(args):
    from .flows.catalog import build

    t0 = time.perf_counter()
    model = build(args.model, level=args.level, Re=args.re, backend=args.backend)
    print(f"{model.summary()}  [built in {time.perf_counter() - t0:.1f} s]", flush=True)
    return model


def cmd_eigs(args) -> int:
    from .plotting import plot_spectrum, save

    out = Path(args.out)
    model = _model(args)
    sigma = model.eig_shift if args.sigma is None else args.sigma
    lam = model.sys.eigs(k=args.k, sigma=sigma)
    print(f"{args.k} finite eigenvalues nearest {sigma}:")
    for z in lam:
        print(f"  {z.real:+.6f} {z.imag:+.6f}j")
    title = f"Finite eigenvalues nearest {sigma:g}, level {args.level}, Re {args.re:g}"
    path = save(plot_spectrum({f"Re={args.re:g}": lam}, title=title), out / "spectrum.png")
    print(f"wrote {path}")
    return 0


def _writable(path: Path) -> Path:
    """``path`` after checking that a file can be written there (before any long computation)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a"):
            pass
    except OSError as exc:
        raise OSError(f"cannot write the output file {path}: {exc.strerror or exc}") from None
    return path


def cmd_lqr(args) -> int:
    from .io import save_feedback, save_result

    output = _writable(Path(args.out) / f"K.{args.format}")
    model = _model(args)
    t0 = time.perf_counter()
    res = model.sys.lqr(lam=args.lam, method=args.method, tol=args.tol, shifts=args.shifts, adi_tol=args.adi_tol,
                        on_failure="warn")
    hist = res.history
    print(hist.table())
    print(f"method {hist.method}; K0: {hist.K0_source}; certified relative residual {hist.certified_residual:.3e}; "
          f"max Re(closed-loop eigenvalue) {res.E.real.max():.4f} ({hist.closed_loop['method']}); "
          f"{time.perf_counter() - t0:.2f} s")
    print("time per phase: " + ", ".join(f"{k} {v:.2f} s" for k, v in hist.timings.items()))
    if args.format == "npz":  # the whole result, with what it was computed for
        path = save_result(res, output, level=args.level, Re=args.re, tol=args.tol)
    else:
        path = save_feedback(res.K, output)
    print(f"wrote K ({res.K.shape[0]} x {res.K.shape[1]}) to {path}")
    return 0 if hist.converged else 1


def cmd_sweep(args) -> int:
    from .sweep import SweepGrid, run_sweep

    defaults = MODELS[args.model]
    grid = SweepGrid(levels=args.levels or [defaults.level], re=args.res or [defaults.Re], lams=args.lams,
                     methods=args.methods, tol=args.tol, model=args.model, backend=args.backend)
    result = run_sweep(grid, args.out, workers=args.workers, scheduler=args.scheduler, save_K=args.save_K)
    print(result.table())
    print(f"wrote {result.path}")
    return 0 if not result.failed and all(r["converged"] for r in result.rows.values()) else 1


def cmd_demo(args) -> int:
    from .report import run_demo

    return run_demo(args)


def _saved_feedback(args) -> tuple[np.ndarray | None, dict]:
    """``--K``: the feedback and what it was computed for (level, Re, weights; empty for ``.mtx``)."""
    from .io import load_feedback, load_result

    if not args.K:
        return None, {}
    if Path(args.K).suffix == ".npz":
        saved = load_result(args.K)
        return saved.K, {**saved.metadata, "system_fingerprint": saved.history.fingerprints.get("system")}
    return load_feedback(args.K), {}


def cmd_simulate(args) -> int:
    from .closed_loop import decay_rate, shedding_frequency
    from .flows.export import write_fields, write_time_series
    from .flows.schemes import run_step
    from .flows.simulate import convective_step_limit, initial_perturbation, simulate
    from .plotting import plot_outputs, save

    out = Path(args.out)
    K, computed_for = _saved_feedback(args)
    for key, here in (("level", args.level), ("Re", args.re)):
        if key in computed_for and computed_for[key] != here:
            print(f"warning: K in {args.K} was computed for {key} {computed_for[key]:g}, this run has {key} "
                  f"{here:g}", file=sys.stderr)
    if args.vtk and not args.vtk_every > 0:
        raise ValueError(f"--vtk-every must be positive, got {args.vtk_every:g}")
    model = _model(args)
    if K is not None and K.shape != (model.sys.ninputs, model.sys.n_v):
        raise ValueError(f"K from {args.K} has shape {K.shape}, the model needs {(model.sys.ninputs, model.sys.n_v)}")
    saved_for = computed_for.get("system_fingerprint")
    if saved_for is not None and saved_for != model.sys.fingerprint():
        print(f"warning: K in {args.K} was computed for another system than this model's (the fingerprint of its "
              "matrices differs: another model, level, Re or mesh)", file=sys.stderr)
    args.dt = run_step(args.scheme, args.T, model.setup.time_scale, args.dt)
    limit = convective_step_limit(model)
    if args.scheme == "imex" and args.dt > limit:
        raise ValueError(f"--dt {args.dt:g} exceeds the step that resolves the convection of the IMEX scheme on this "
                         f"mesh, about {limit:.3g} (Courant number 2): choose a smaller --dt or --scheme "
                         "semi-implicit")
    z0 = initial_perturbation(model, amplitude=args.amplitude)
    snapshot_times = np.arange(0.0, args.T + 0.5 * args.dt, args.vtk_every) if args.vtk else ()
    label = "no feedback" if K is None else "K"
    feedbacks = {label: K} if K is None or args.no_reference else {"K": K, "no feedback": None}
    runs = {}
    for name, gain in feedbacks.items():
        print(f"simulating '{name}' to T = {args.T:g} (dt {args.dt:g}, {args.scheme})", flush=True)
        checkpoint = out / "checkpoint.npz" if args.checkpoint and name == label else None
        runs[name] = simulate(model, gain, T=args.T, dt=args.dt, z0=z0, snapshot_times=snapshot_times,
                              checkpoint=checkpoint, scheme=args.scheme)
    written = [runs[label].save(out / "simulation.npz")]
    lam = computed_for.get("weights", {}).get("lam")
    title = f"Nonlinear run, level {args.level}, Re {args.re:g}" + (f", K for λ = {lam:g}" if lam else "")
    written.append(save(plot_outputs(runs, title=title), out / "simulation.png"))
    if args.vtk:
        written.append(write_fields(out / "steady.vtu", model, {"w": model.w_full}, {"pressure": model.steady.chi}))
        for name, run in runs.items():
            written.append(write_time_series(out / ("flow.xdmf" if name == label else "flow_no_feedback.xdmf"),
                                             model, run))
    for name, run in runs.items():
        d = run.decay()
        print(f"{name}: final/peak ‖y‖ = {d['y_final_over_peak']:.3e}, final/peak ‖v-w‖ = "
              f"{d['state_final_over_peak']:.3e}, decay rate {decay_rate(run):.3f}, dominant angular frequency "
              f"{shedding_frequency(run):.3f}")
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


EXAMPLES = {
    "demo": "descriptorlqr demo                      # level 1, Re 300, λ 2: report in out/demo/report.md\n"
            "descriptorlqr demo --level 0 --T 20     # the coarse teaching mesh, in well under a minute",
    "lqr": "descriptorlqr lqr --level 1 --re 300 --lam 1          # writes out/lqr/K.npz\n"
           "descriptorlqr lqr --level 2 --method newton-adi --format mtx",
    "simulate": "descriptorlqr simulate --level 1 --re 300 --K out/lqr/K.npz --vtk   # and the run without K\n"
                "descriptorlqr simulate --level 0 --re 100 --T 5                    # no feedback",
    "eigs": "descriptorlqr eigs --level 1 --re 300 --k 10            # out/eigs/spectrum.png\n"
            "descriptorlqr eigs --level 2 --re 60 --sigma 0.1+2j",
    "sweep": "descriptorlqr sweep --levels 1 2 --re 100 300 500 --lam 1 --workers 2   # out/sweep/sweep.json\n"
             "descriptorlqr sweep --levels 1 2 --re 100 300 500 --lam 1 --workers 2   # again: resumes, runs nothing\n"
             "descriptorlqr sweep --levels 1 --re 100 200 --scheduler tcp://127.0.0.1:8786 --out out/sweep/s.json",
}

DESCRIPTIONS = {
    "demo": "The paper's chain on one model: the spectrum, the Bernoulli K0, Newton-ADI for K, and three "
            "nonlinear closed-loop runs (no feedback, K0, K) with figures, a GIF, ParaView files and report.md.",
    "lqr": "Compute the Riccati feedback K of the linearised flow (certified: its residual is recomputed from the "
           "factor and its closed loop checked) and write it with level, Re, lambda, tolerance and history.",
    "simulate": "One nonlinear run of the Navier-Stokes equations from the steady state plus a perturbation, with "
                "the feedback u = -K (v - w) of a saved K; with K the uncontrolled run is shown beside it.",
    "eigs": "Finite eigenvalues of the linearised flow nearest a shift (shift-and-invert on the saddle-point "
            "pencil), printed and plotted with their complex conjugates.",
    "sweep": "Independent LQR solves over levels x Re x lambda x methods, one after another or as Dask tasks "
             "(--workers N: a local cluster, one BLAS thread per worker; --scheduler: a running cluster). Every row "
             "(status, history, K norm, time, worker, peak memory) goes into one JSON file as it finishes; run "
             "again on the same file to resume (finished rows are kept, failed and missing ones run).",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="descriptorlqr", formatter_class=argparse.RawDescriptionHelpFormatter,
        description=textwrap.fill("Riccati-based boundary feedback for the von Karman vortex street (Baensch, "
                                  "Benner, Saak, Weichelt 2015): Taylor-Hood models, LQR by RADI or Newton-ADI, "
                                  "nonlinear closed loops.", 88),
        epilog="Every command writes to --out (default out/<command>/).  `descriptorlqr COMMAND -h` has examples.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress of every phase")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_demo_parser, _simulate_parser, _lqr_parser, _eigs_parser, _sweep_parser):
        add(sub)
    return parser


def _subcommand(sub, name, help):
    """A subcommand with its description and examples."""
    examples = textwrap.indent(EXAMPLES[name], "  ")
    return sub.add_parser(name, help=help, description=textwrap.fill(DESCRIPTIONS[name], 88),
                          epilog=f"examples:\n{examples}", formatter_class=argparse.RawDescriptionHelpFormatter)


def _command(sub, name, help):
    """A subcommand on a flow model: model, level, Re, backend, output folder."""
    p = _subcommand(sub, name, help)
    p.add_argument("--model", default="von-karman", choices=sorted(MODELS),
                   help="the flow: the paper's vortex street (default) or the DFG cylinder with two jets")
    defaults = ", ".join(f"{k} {v.level}" for k, v in MODELS.items())
    p.add_argument("--level", type=int, default=None, help=f"refinement level (default: {defaults})")
    defaults = ", ".join(f"{k} {v.Re:g}" for k, v in MODELS.items())
    p.add_argument("--re", type=float, default=None, help=f"Reynolds number (default: {defaults})")
    p.add_argument("--backend", default="auto", choices=BACKENDS, help="sparse direct solver (default auto)")
    p.add_argument("--out", default=f"out/{name}", help=f"output folder (default out/{name})")
    return p


def _run_options(p, field):
    """The options of a nonlinear run (time, scheme, step, amplitude); ``field`` names the model's default time."""
    defaults = ", ".join(f"{k} {getattr(v, field):g}" for k, v in MODELS.items())
    p.add_argument("--T", type=float, default=None, help=f"simulated time (default: {defaults})")
    p.add_argument("--scheme", default=None, choices=SCHEMES,
                   help="time stepping (default: the model's, semi-implicit). semi-implicit: convection "
                        "implicit, dt limited by accuracy; imex: convection explicit, dt limited by the mesh's "
                        "convective step limit")
    p.add_argument("--dt", type=float, default=None,
                   help=f"time step (default {DEFAULT_STEP['semi-implicit']:g} semi-implicit, "
                        f"{DEFAULT_STEP['imex']:g} imex; with --scheme imex the command refuses one beyond the "
                        "convective limit of the mesh)")
    p.add_argument("--amplitude", type=float, default=1e-2, help="initial perturbation amplitude (default 1e-2)")


def _demo_parser(sub) -> None:
    """``descriptorlqr demo``."""
    p = _command(sub, "demo", "the main job on its defaults: level 1, Re 300, lambda 2, three closed-loop runs")
    p.add_argument("--k", type=int, default=12, help="eigenvalues to compute (default 12)")
    p.add_argument("--lam", type=float, default=None, help="output weight lambda (default: von-karman 2, as in "
                   "section 4.5; cylinder 1)")
    _run_options(p, "T_demo")
    p.add_argument("--no-gif", action="store_true", help="skip the animation")
    p.add_argument("--output-feedback", action="store_true",
                   help="also run LQG from the model's probes: full-order and reduced compensators, their linear "
                        "loops, and the controllers on nearby plants (Re -10 %%, +10 %%, the next finer level)")
    p.add_argument("--error-bounds", type=float, nargs="+", default=[1e-1, 1e-2, 1e-3],
                   help="with --output-feedback: the reduced compensators' orders are the smallest whose LQG "
                        "balanced-truncation error bound meets each of these (default 0.1 0.01 0.001)")
    p.add_argument("--order", type=int, default=None, help="with --output-feedback: one more reduced order")
    p.add_argument("--no-robustness", action="store_true",
                   help="with --output-feedback: skip the runs on nearby plants")
    p.add_argument("--noise", type=float, default=0.0, help="measurement noise std for the LQG runs (default 0)")
    p.set_defaults(func=cmd_demo)


def _simulate_parser(sub) -> None:
    """``descriptorlqr simulate``."""
    p = _command(sub, "simulate", "one nonlinear closed-loop run from a saved K (.npz result or .mtx)")
    p.add_argument("--K", default=None, help="feedback: a result K.npz of `lqr` (its level and Re are checked) or a "
                   "Matrix Market K.mtx (default: no feedback)")
    _run_options(p, "T_simulate")
    p.add_argument("--no-reference", action="store_true", help="with --K: skip the run without feedback")
    p.add_argument("--vtk", action="store_true", help="also write ParaView files: flow.xdmf (+ .h5, snapshots "
                   "every --vtk-every) and steady.vtu")
    p.add_argument("--vtk-every", type=float, default=0.5, help="time between ParaView snapshots (default 0.5)")
    p.add_argument("--checkpoint", action="store_true", help="write/resume OUT/checkpoint.npz")
    p.set_defaults(func=cmd_simulate)


def _lqr_parser(sub) -> None:
    """``descriptorlqr lqr``: its choices are the solvers' (:mod:`descriptorlqr.choices`)."""
    p = _command(sub, "lqr", "compute the Riccati feedback K and write it (OUT/K.npz, or K.mtx)")
    p.add_argument("--lam", type=float, default=1.0, help="output weight lambda (default 1)")
    p.add_argument("--method", default="auto", choices=METHODS,
                   help="algorithm (default auto: dense for small systems, else RADI)")
    p.add_argument("--tol", type=float, default=1e-10, help="relative Riccati residual tolerance (default 1e-10)")
    p.add_argument("--adi-tol", default=None, choices=ADI_TOLERANCES,
                   help="Newton-ADI only: inexact forcing rule with line search, or exact ADI (default quadratic)")
    strategies = sorted({s for known in SHIFT_STRATEGIES.values() for s in known})
    p.add_argument("--shifts", default="auto", choices=["auto", *strategies],
                   help="ADI shift strategy (default auto: " + ", ".join(f"{DEFAULT_SHIFTS[m]} for {m}"
                                                                          for m in DEFAULT_SHIFTS) + ")")
    p.add_argument("--format", default="npz", choices=["npz", "mtx"],
                   help="npz (default): K, the factor, the history and level/Re/lambda/tol, for `simulate --K`; "
                        "mtx: K alone as Matrix Market")
    p.set_defaults(func=cmd_lqr)


def _eigs_parser(sub) -> None:
    """``descriptorlqr eigs``."""
    p = _command(sub, "eigs", "finite eigenvalues of the linearised flow near a shift")
    p.add_argument("--k", type=int, default=10, help="number of eigenvalues (default 10)")
    p.add_argument("--sigma", type=complex, default=None,
                   help="shift-and-invert centre (default: the model's eig_shift, near the shedding pair)")
    p.set_defaults(func=cmd_eigs)


def _sweep_parser(sub) -> None:
    """``descriptorlqr sweep``."""
    p = _subcommand(sub, "sweep", "a grid of LQR solves, serially or on Dask workers, in one resumable JSON file")
    p.add_argument("--model", default="von-karman", choices=sorted(MODELS), help="the flow (default von-karman)")
    p.add_argument("--levels", type=int, nargs="+", default=None, help="refinement levels (default: the model's)")
    p.add_argument("--re", dest="res", type=float, nargs="+", default=None,
                   help="Reynolds numbers (default: the model's)")
    p.add_argument("--lam", dest="lams", type=float, nargs="+", default=[1.0], help="output weights (default 1)")
    p.add_argument("--method", dest="methods", nargs="+", default=["radi"], choices=METHODS,
                   help="algorithms (default radi)")
    p.add_argument("--tol", type=float, default=1e-10, help="relative Riccati residual tolerance (default 1e-10)")
    p.add_argument("--backend", default="auto", choices=BACKENDS, help="sparse direct solver (default auto)")
    p.add_argument("--workers", type=int, default=0,
                   help="Dask worker processes of a local cluster, one BLAS thread each (default 0: one row after "
                        "another in this process, with its BLAS threads)")
    p.add_argument("--scheduler", default=None, help="address of a running Dask scheduler (tcp://host:port) to run "
                   "the rows on instead of --workers")
    p.add_argument("--out", default="out/sweep/sweep.json", help="the sweep file, resumed when it exists "
                   "(default out/sweep/sweep.json)")
    p.add_argument("--save-K", dest="save_K", action="store_true", help="also save each K as .npy in OUT's folder "
                   "(<OUT stem>_K/)")
    p.set_defaults(func=cmd_sweep)


def _model_defaults(args) -> None:
    """Fill the options left unset with the defaults of the chosen model (``flows.catalog.MODELS``)."""
    model = MODELS[args.model]
    for option, value in (("level", model.level), ("re", model.Re), ("lam", model.lam), ("scheme", model.scheme),
                          ("T", model.T_demo if args.command == "demo" else model.T_simulate)):
        if getattr(args, option, 0) is None:
            setattr(args, option, value)


def _refuse_options_before_the_command(parser: argparse.ArgumentParser, argv: list[str]) -> None:
    """Name the unknown options of a command line without a command (argparse would only ask for COMMAND)."""
    commands = set(EXAMPLES)
    if any(token in commands for token in argv):
        return
    known = {"-h", "--help", "--version", "-v", "--verbose"}
    unknown = [token for token in argv if token.startswith("-") and token not in known]
    if unknown:
        parser.error(f"unrecognized arguments: {' '.join(unknown)}; the options of a command go after it "
                     f"(descriptorlqr COMMAND --help lists them; commands: {', '.join(sorted(commands))})")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``descriptorlqr`` console script.

    Every error of a command (a bad argument, a file that cannot be read or written, a solver
    that fails) is one line on stderr and exit code 2; a run that finishes unconverged is exit 1.
    """
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    _refuse_options_before_the_command(parser, argv)
    args = parser.parse_args(argv)
    _model_defaults(args)
    import matplotlib

    matplotlib.use("Agg")  # the commands only write figure files: no window, whatever the machine has
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except (ValueError, RuntimeError, TypeError, OSError, ArithmeticError) as exc:
        if args.verbose:
            logging.getLogger(__name__).exception("the command failed")
        message = " ".join(str(exc).split()) or type(exc).__name__
        print(f"descriptorlqr {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
