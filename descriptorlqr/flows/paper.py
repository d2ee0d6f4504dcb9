"""Published values of the reference paper (Bänsch, Benner, Saak, Weichelt, SIAM J. Sci. Comput. 2015).

The models are calibrated against Table 1 and the benchmarks print their times beside Table 2.
"""

from __future__ import annotations

__all__ = ["PAPER_TABLE1", "PAPER_TABLE2"]

#: Table 1: free velocity / pressure unknowns of refinement levels 1-6.
PAPER_TABLE1: dict[int, tuple[int, int]] = {
    1: (4796, 672),
    2: (12292, 1650),
    3: (28914, 3784),
    4: (64634, 8318),
    5: (140110, 17878),
    6: (296888, 37601),
}

#: Table 2: seconds of the Newton–ADI feedback computation (MATLAB, 12 cores), ``level → {Re: s}``,
#: at λ = 1 with the paper's stopping rules (K change 1e-8, ADI K change 1e-7).
PAPER_TABLE2: dict[int, dict[int, float]] = {
    1: {100: 2.2e2, 200: 5.0e2, 300: 4.2e2, 400: 6.4e2, 500: 9.5e2},
    2: {100: 4.4e2, 200: 1.5e3, 300: 1.6e3, 400: 1.7e3, 500: 2.5e3},
    3: {100: 1.3e3, 200: 4.6e3, 300: 7.3e3, 400: 9.1e3, 500: 1.2e4},
    4: {100: 2.6e3, 200: 1.1e4, 300: 1.7e4, 400: 2.4e4, 500: 3.2e4},
    5: {100: 1.0e4, 200: 2.6e4, 300: 4.7e4, 400: 5.9e4, 500: 7.1e4},
    6: {100: 2.5e4, 200: 4.6e4, 300: 7.0e4, 400: 1.1e5, 500: 1.5e5},
}
