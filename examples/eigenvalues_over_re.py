"""Figure 2: finite eigenvalues of the pencil (2.5) near iR for Re = 100 ... 500.

    python examples/eigenvalues_over_re.py --level 1 --re 100 200 300 400 500
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from descriptorlqr import von_karman
from descriptorlqr.plotting import plot_spectrum, save
from descriptorlqr.spectrum import eigs_near


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--level", type=int, default=1)
    ap.add_argument("--re", type=float, nargs="+", default=[100, 200, 300, 400, 500])
    ap.add_argument("--k", type=int, default=12, help="eigenvalues per shift")
    ap.add_argument("--out", default="out/examples/eigenvalues")
    args = ap.parse_args(argv)
    spectra, data = {}, {}
    for Re in args.re:
        lam = eigs_near(von_karman(level=args.level, Re=Re).sys, k=args.k)
        spectra[f"Re={Re:g}"] = lam
        data[f"{Re:g}"] = {"eigenvalues": [[z.real, z.imag] for z in lam],
                           "unstable": [[z.real, z.imag] for z in lam if z.real > 0]}
        print(f"Re={Re:g}: rightmost {lam[0]:.4f}, unstable: {sum(z.real > 0 for z in lam)}")
    out = Path(args.out)
    save(plot_spectrum(spectra, title=f"Eigenvalues near iR, level {args.level} (Figure 2)"), out / "figure2.png")
    (out / "figure2.json").write_text(json.dumps(data, indent=2))
    print(f"wrote {out}/figure2.png and figure2.json")
    return data


if __name__ == "__main__":
    main()
