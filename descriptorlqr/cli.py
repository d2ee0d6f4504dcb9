"""The ``descriptorlqr`` command."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

__all__ = ["main"]


def _model(args):
    from .flows.model import von_karman

    t0 = time.perf_counter()
    model = von_karman(level=args.level, Re=args.re, backend=args.backend)
    print(f"{model.summary()}  [built in {time.perf_counter() - t0:.1f} s]", flush=True)
    return model


def cmd_eigs(args) -> int:
    from .flows.model import SHEDDING_SHIFT
    from .plotting import plot_spectrum, save

    model = _model(args)
    sigma = SHEDDING_SHIFT if args.sigma is None else args.sigma
    lam = model.sys.eigs(k=args.k, sigma=sigma)
    print(f"{args.k} finite eigenvalues nearest {sigma}:")
    for z in lam:
        print(f"  {z.real:+.6f} {z.imag:+.6f}j")
    out = Path(args.out)
    save(plot_spectrum({f"Re={args.re:g}": lam}), out / "spectrum.png")
    print(f"wrote {out / 'spectrum.png'}")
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

    output = _writable(args.output)
    model = _model(args)
    t0 = time.perf_counter()
    extra = {"adi_tol": args.adi_tol} if args.method == "newton-adi" else {}
    res = model.sys.lqr(lam=args.lam, method=args.method, tol=args.tol, shifts=args.shifts, verbose=True,
                        on_failure="warn", **extra)
    hist = res.history
    print(hist.table())
    print(f"method {hist.method}; K0: {hist.K0_source}; certified relative residual {hist.certified_residual:.3e}; "
          f"max Re(closed-loop eigenvalue) {res.E.real.max():.4f} ({hist.closed_loop['method']}); "
          f"{time.perf_counter() - t0:.2f} s")
    print("time per phase: " + ", ".join(f"{k} {v:.2f} s" for k, v in hist.timings.items()))
    if output.suffix == ".npz":  # the whole result, with what it was computed for
        path = save_result(res, output, level=args.level, Re=args.re, tol=args.tol)
    else:
        path = save_feedback(res.K, output)
    print(f"wrote K ({res.K.shape[0]} x {res.K.shape[1]}) to {path}")
    return 0 if hist.converged else 1


def cmd_demo(args) -> int:
    from .report import run_demo

    return run_demo(args)


def cmd_simulate(args) -> int:
    from .closed_loop import decay_rate, shedding_frequency
    from .flows.simulate import convective_step_limit, initial_perturbation, simulate
    from .io import load_feedback, load_result
    from .plotting import plot_outputs, save

    K, computed_for = None, {}
    if args.K and Path(args.K).suffix == ".npz":
        saved = load_result(args.K)
        K, computed_for = saved.K, saved.metadata
    elif args.K:
        K = load_feedback(args.K)
    for key, here in (("level", args.level), ("Re", args.re)):
        if key in computed_for and computed_for[key] != here:
            print(f"warning: K in {args.K} was computed for {key} {computed_for[key]:g}, this run has {key} "
                  f"{here:g}", file=sys.stderr)
    model = _model(args)
    if K is not None and K.shape != (model.sys.ninputs, model.sys.n_v):
        raise ValueError(f"K from {args.K} has shape {K.shape}, the model needs {(model.sys.ninputs, model.sys.n_v)}")
    limit = convective_step_limit(model)
    if args.dt > limit:
        raise ValueError(f"--dt {args.dt:g} exceeds the step that resolves the convection on this mesh, about "
                         f"{limit:.3g} (Courant number 2): choose a smaller --dt")
    z0 = initial_perturbation(model, amplitude=args.amplitude)
    res = simulate(model, K, T=args.T, dt=args.dt, z0=z0, progress=True,
                   checkpoint=Path(args.out) / "checkpoint.npz" if args.checkpoint else None)
    out = Path(args.out)
    res.save(out / "simulation.npz")
    save(plot_outputs({"K" if K is not None else "no feedback": res}), out / "simulation.png")
    d = res.decay()
    print(f"final/peak ‖y‖ = {d['y_final_over_peak']:.3e}, final/peak ‖v-w‖ = {d['state_final_over_peak']:.3e}, "
          f"decay rate {decay_rate(res):.3f}, dominant angular frequency {shedding_frequency(res):.3f}")
    print(f"wrote {out / 'simulation.npz'} and {out / 'simulation.png'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="descriptorlqr", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress of every phase")
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p, level=1, re=300.0, out="out"):
        p.add_argument("--level", type=int, default=level, help=f"refinement level 0-6 (default {level})")
        p.add_argument("--re", type=float, default=re, help=f"Reynolds number (default {re:g})")
        p.add_argument("--backend", default="auto", choices=["auto", "pardiso", "superlu"],
                       help="sparse direct solver (default auto)")
        p.add_argument("--out", default=out, help=f"output folder (default {out})")

    p = sub.add_parser("demo", help="the main job on its defaults: level 1, Re 300, lambda 2, three closed-loop runs")
    common(p, out="out/demo")
    p.add_argument("--k", type=int, default=12, help="eigenvalues to compute (default 12)")
    p.add_argument("--lam", type=float, default=2.0, help="output weight lambda (default 2, section 4.5)")
    p.add_argument("--T", type=float, default=60.0, help="simulated time (default 60)")
    p.add_argument("--dt", type=float, default=0.01, help="time step (default 0.01)")
    p.add_argument("--amplitude", type=float, default=1e-2, help="initial perturbation amplitude (default 1e-2)")
    p.add_argument("--no-gif", action="store_true", help="skip the animation")
    p.add_argument("--output-feedback", action="store_true",
                   help="also run LQG from the model's probes: full-order and reduced compensators")
    p.add_argument("--order", type=int, default=50, help="order of the reduced compensator (default 50)")
    p.add_argument("--noise", type=float, default=0.0, help="measurement noise std for the LQG runs (default 0)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("simulate", help="one nonlinear closed-loop run from a saved K (.npz result or .mtx)")
    common(p, out="out/simulate")
    p.add_argument("--K", default=None, help="feedback: a result K.npz of `lqr` (its level and Re are checked) or a "
                   "Matrix Market K.mtx (default: no feedback)")
    p.add_argument("--T", type=float, default=40.0, help="simulated time (default 40)")
    p.add_argument("--dt", type=float, default=0.01, help="time step (default 0.01)")
    p.add_argument("--amplitude", type=float, default=1e-2, help="initial perturbation amplitude (default 1e-2)")
    p.add_argument("--checkpoint", action="store_true", help="write/resume out/.../checkpoint.npz")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("lqr", help="compute the Riccati feedback K and write it (.npz result or .mtx)")
    common(p)
    p.add_argument("--lam", type=float, default=1.0, help="output weight lambda (default 1)")
    p.add_argument("--method", default="auto", choices=["auto", "newton-adi", "radi", "dense"],
                   help="algorithm (default auto: dense for small systems, else RADI)")
    p.add_argument("--tol", type=float, default=1e-10, help="relative Riccati residual tolerance (default 1e-10)")
    p.add_argument("--adi-tol", default="quadratic", choices=["quadratic", "superlinear", "linear", "exact"],
                   help="Newton-ADI: inexact forcing rule with line search, or exact ADI (default quadratic)")
    p.add_argument("--shifts", default="penzl", choices=["penzl", "projection", "hamiltonian"],
                   help="ADI shift strategy (default penzl)")
    p.add_argument("-o", "--output", default="out/K.npz",
                   help="result file: .npz keeps K, the factor, the history and level/Re/λ (default out/K.npz); "
                        ".mtx writes K alone as Matrix Market")
    p.set_defaults(func=cmd_lqr)

    p = sub.add_parser("eigs", help="finite eigenvalues of the linearised flow near a shift")
    common(p)
    p.add_argument("--k", type=int, default=10, help="number of eigenvalues (default 10)")
    p.add_argument("--sigma", type=complex, default=None,
                   help="shift-and-invert centre (default: flows.model.SHEDDING_SHIFT, near the shedding pair)")
    p.set_defaults(func=cmd_eigs)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``descriptorlqr`` console script.

    Every error of a command (a bad argument, a file that cannot be read or written, a solver
    that fails) is one line on stderr and exit code 2; a run that finishes unconverged is exit 1.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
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
