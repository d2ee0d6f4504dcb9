"""The ``descriptorlqr`` command."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["main"]


def _model(args):
    from .flows.model import von_karman

    t0 = time.perf_counter()
    model = von_karman(level=args.level, Re=args.re, backend=args.backend)
    print(f"{model.summary()}  [built in {time.perf_counter() - t0:.1f} s]", flush=True)
    return model


def cmd_eigs(args) -> int:
    from .plotting import plot_spectrum, save

    model = _model(args)
    lam = model.sys.eigs(k=args.k, sigma=args.sigma)
    print(f"{args.k} finite eigenvalues nearest {args.sigma}:")
    for z in lam:
        print(f"  {z.real:+.6f} {z.imag:+.6f}j")
    out = Path(args.out)
    save(plot_spectrum({f"Re={args.re:g}": lam}), out / "spectrum.png")
    print(f"wrote {out / 'spectrum.png'}")
    return 0


def cmd_demo(args) -> int:
    from .plotting import plot_spectrum, save

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = _model(args)
    s = model.sizes()
    print(f"sizes: n_v={s['n_v']} n_p={s['n_p']}  (paper Table 1: {s['paper_n_v']} / {s['paper_n_p']})")
    lam = model.sys.eigs(k=args.k, sigma=0.5 + 3j)
    unstable = lam[lam.real > 0]
    print(f"finite eigenvalues nearest 0.5+3j (k={args.k}); unstable: "
          + (", ".join(f"{z.real:+.4f}{z.imag:+.4f}j" for z in unstable) or "none"))
    save(plot_spectrum({f"Re={args.re:g}": np.concatenate([lam, lam.conj()])},
                       title=f"Finite eigenvalues, level {args.level}, Re={args.re:g}"), out / "spectrum.png")
    summary = {"sizes": s, "unstable": [[z.real, z.imag] for z in unstable], "timings": model.timings}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"wrote {out / 'spectrum.png'} and {out / 'summary.json'}")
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

    p = sub.add_parser("demo", help="the main job on its defaults: level 1, Re 300")
    common(p, out="out/demo")
    p.add_argument("--k", type=int, default=12, help="eigenvalues to compute (default 12)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("eigs", help="finite eigenvalues of the linearised flow near a shift")
    common(p)
    p.add_argument("--k", type=int, default=10, help="number of eigenvalues (default 10)")
    p.add_argument("--sigma", type=complex, default=0.5 + 3j, help="shift (default 0.5+3j)")
    p.set_defaults(func=cmd_eigs)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``descriptorlqr`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except (ValueError, RuntimeError) as exc:
        print(f"descriptorlqr {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
