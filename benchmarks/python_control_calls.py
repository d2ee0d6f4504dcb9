"""The calls a python-control user makes, each run here and in a baseline checkout, against python-control.

    python benchmarks/python_control_calls.py [--baseline-tree ../baseline] [--out out/python_control_calls/table]

Each call is one snippet run in a fresh interpreter (this tree, and the baseline's with
``--baseline-tree``); it prints what happened: the largest relative difference from
python-control's answer, or the first line of the error raised.  Writes ``<out>.json`` and the
table ``<out>.md`` (call | python-control | baseline | now).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from baseline_tree import comparison_arguments, run_in_tree, write_results  # noqa: E402

#: Shared by every snippet: a 4-state unstable plant (two inputs, two outputs), its weights, a reporter.
SETUP = r"""
import control, descriptorlqr as dl
rng = np.random.default_rng(37)
A = rng.standard_normal((4, 4)) + 0.5 * np.eye(4)
B, C = rng.standard_normal((4, 2)), rng.standard_normal((2, 4))
ss = control.ss(A, B, C, np.zeros((2, 2)))
Q, R, N = np.diag([1.0, 0.0, 2.0, 1.0]), np.diag([1.0, 2.0]), 0.1 * np.ones((4, 2))
QN, RN = np.eye(2), np.diag([0.1, 0.2])
def rel(a, b):
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(np.asarray(b)))
def report(value):
    print(json.dumps({"ok": True, "result": value}))
try:
    exec(sys.argv[1])
except Exception as exc:
    print(json.dumps({"ok": False, "error": f"{type(exc).__name__}: {' '.join(str(exc).split())[:110]}"}))
"""

#: ``(call shown in the table, python-control's answer in words, snippet)``; a snippet reports a string.
CALLS = [
    ("lqr(ss, Q, R), Q singular", "K, X, E", "K, X, E = dl.lqr(ss, Q, R); Kc, Xc, _ = control.lqr(ss, Q, R); "
     "report(f'K {rel(K, Kc):.0e}, X {rel(X, Xc):.0e}')"),
    ("lqr(A, B, Q, R)", "K, X, E", "K, X, E = dl.lqr(A, B, Q, R); "
     "report(f'K {rel(K, control.lqr(A, B, Q, R)[0]):.0e}')"),
    ("lqr(ss, Q, R, N)", "K, X, E", "K, X, E = dl.lqr(ss, Q + np.eye(4), R, N); "
     "report(f'K {rel(K, control.lqr(ss, Q + np.eye(4), R, N)[0]):.0e}')"),
    ("lqr(ss, Q, R, method='scipy')", "K, X, E", "K = dl.lqr(ss, Q, R, method='scipy')[0]; "
     "report(f'K {rel(K, control.lqr(ss, Q, R, method=\"scipy\")[0]):.0e}')"),
    ("lqr(ss, Q, R, integral_action=C_i)", "K (2 × 5)", "Qi = np.eye(5); "
     "K = dl.lqr(ss, Qi, R, integral_action=C[:1])[0]; "
     "report(f'K {rel(K, control.lqr(ss, Qi, R, integral_action=C[:1])[0]):.0e}')"),
    ("care(A, B, Q)", "X, L, G", "X, L, G = dl.care(A, B, Q); "
     "report(f'X {rel(X, control.care(A, B, Q)[0]):.0e}')"),
    ("care(A, B, Q, R, S, E)", "X, L, G", "E = np.diag([1.0, 2.0, 3.0, 4.0]); "
     "X, L, G = dl.care(A, B, Q + np.eye(4), R, N, E); "
     "report(f'X {rel(X, control.care(A, B, Q + np.eye(4), R, N, E)[0]):.0e}')"),
    ("lqe(ss, QN, RN)", "L, P, E", "L, P, E = dl.lqe(ss, QN, RN); "
     "report(f'L {rel(L, control.lqe(ss, QN, RN)[0]):.0e}')"),
    ("lqe(A, G, C, QN, RN)", "L, P, E", "L, P, E = dl.lqe(A, B, C, QN, RN); "
     "report(f'L {rel(L, control.lqe(A, B, C, QN, RN)[0]):.0e}')"),
    ("lqr of a discrete-time ss", "dlqr's answer", "dl.lqr(control.ss(A / 9, B, C, 0, dt=0.1), Q, R); "
     "report('answered')"),
    ("except control.ControlArgument", "catches", "try:\n    dl.lqr(ss, lam=-1.0)\nexcept control.ControlArgument:\n"
     "    report('caught')"),
    ("sys.poles()", "poles", "p = dl.DescriptorSystem.from_statespace(ss).poles(); "
     "report(f'{rel(np.sort_complex(p), np.sort_complex(ss.poles())):.0e}')"),
    ("sys.dcgain(), sys.evalfr(1j)", "gains", "s = dl.DescriptorSystem.from_statespace(ss); "
     "report(f'{max(rel(s.dcgain(), ss.dcgain()), rel(s.evalfr(1j), control.evalfr(ss, 1j))):.0e}')"),
    ("sys.frequency_response(omega)", "FRD, Bode", "w = np.logspace(-1, 1, 20); "
     "fr = dl.DescriptorSystem.from_statespace(ss).frequency_response(w); "
     "report(f'{rel(fr.frdata, control.frequency_response(ss, w).frdata):.0e}')"),
    ("sys.feedback(K)", "ss(A − BK, ...)", "s = dl.DescriptorSystem.from_statespace(ss); K = s.lqr(lam=1.0).K; "
     "report(f'{rel(np.sort_complex(s.feedback(K).poles()), np.sort_complex(np.linalg.eigvals(A - B @ K))):.0e}')"),
    ("sys.step_response(T)", "TimeResponseData", "stable = control.ss(-np.eye(4) + A / 9, B, C, 0); "
     "T = np.linspace(0, 5, 2001); r = dl.DescriptorSystem.from_statespace(stable).step_response(T); "
     "report(f'{rel(r.outputs, control.step_response(stable, T).outputs):.0e}')"),
    ("feedback(plant, reduced LQG)", "stable loop", "s = dl.DescriptorSystem.from_statespace(ss); "
     "K, S, _ = s.lqr(lam=1.0); "
     "L, P, _ = s.lqe(rv=0.1); red = dl.reduce_lqg(s, K, L, S.Z, P.Z, order=4); "
     "report(f'max Re {control.feedback(s.to_statespace(), red.statespace()).poles().real.max():.2f}')"),
    ("lqg(sys, Q, R, QN, RN)", "(no lqg)", "comp = dl.lqg(ss, Q + np.eye(4), R, QN, RN); "
     "report(f'max Re {comp.closed_loop(dl.DescriptorSystem.from_statespace(ss)).poles().real.max():.2f}')"),
]


def main() -> int:
    args = comparison_arguments(__doc__, "out/python_control_calls/table")
    here = Path(__file__).resolve().parents[1]
    rows, lines = [], ["| call | python-control | baseline | now |", "|---|---|---|---|"]
    for call, answer, snippet in CALLS:
        now = run_in_tree(here, SETUP, snippet)
        base = run_in_tree(args.baseline_tree, SETUP, snippet) if args.baseline_tree else None
        rows.append({"call": call, "python_control": answer, "now": now, "baseline": base})

        def cell(row):
            if row is None:
                return "–"
            return row["result"] if row.get("ok") else row["error"].replace("|", "\\|")
        lines.append(f"| `{call}` | {answer} | {cell(base)} | {cell(now)} |")
    write_results(args.out, rows, "\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
