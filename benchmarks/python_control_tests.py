"""python-control's own tests of ``lqr``, ``lqe`` and ``care``, run against descriptorlqr's.

For each method, pytest runs python-control's ``statefbk_test.py``, ``mateqn_test.py`` and
``stochsys_test.py`` (from the installed ``control`` package) in a subprocess, in a temporary
directory with an empty ``pytest.ini`` (this repository's conftest and settings stay out), with
the plugin :mod:`python_control_plugin`.  The plugin replaces python-control's ``lqr``, ``lqe``
and ``care`` wherever the tests find them (``control.lqr``, ``control.statefbk.lqr``,
``control.mateqn.care``, ...) by wrappers that hand the same call to ``descriptorlqr.lqr``,
``lqe`` and ``care``, adding ``method=<method>`` only when the call names no ``method`` (a
``method=`` of python-control's, ``'slycot'``, ``'scipy'`` or ``None``, goes through as it is).
Nothing else is translated: the run measures whether descriptorlqr accepts python-control's call
forms.

Only the tests that called a wrapper count.  Per method: those tests, passed, failed, skipped,
and the failures by cause: a refusal (descriptorlqr's ``ControlArgument``/``ControlDimension``
where python-control answers), a wrong number (``AssertionError``), another exception (named,
raised in descriptorlqr or in the test on its result), or an expected exception not satisfied (a
``pytest.raises`` around a wrapper call, e.g. python-control's ``ControlArgument``, that
descriptorlqr's error did not satisfy: another class, another message, or none raised).

    PYTHONPATH=. python benchmarks/python_control_tests.py
    PYTHONPATH=. python benchmarks/python_control_tests.py --methods auto radi

Writes ``out/python_control_tests/<method>.json`` (counts, causes, every counted test with its
wrapper calls), ``<method>.log`` (pytest's output) and ``summary.md`` (printed: the counts, the
causes with an example test each, the ``pytest.raises`` outcomes and the call forms the tests use).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import control

import descriptorlqr

sys.path.insert(0, str(Path(__file__).parent))
from lqr_levels import provenance  # noqa: E402

METHODS = ("auto", "dense", "radi", "newton-adi")
TEST_DIR = Path(control.__file__).parent / "tests"
TEST_FILES = ("statefbk_test.py", "mateqn_test.py", "stochsys_test.py")
REFUSALS = {"ControlArgument", "ControlDimension"}
CATEGORIES = ("refusal", "wrong number", "other exception", "expected exception not satisfied")


def run_tests(method: str, out: Path, timeout: float) -> dict:
    """Run the test files with the plugin for ``method``: the plugin's records, the time and pytest's exit code."""
    with tempfile.TemporaryDirectory() as tmp:
        ini, record = Path(tmp) / "pytest.ini", Path(tmp) / "record.json"
        ini.write_text("[pytest]\n")
        package_root = Path(descriptorlqr.__file__).resolve().parents[1]
        path = os.pathsep.join([str(Path(__file__).parent), str(package_root), os.environ.get("PYTHONPATH", "")])
        command = [sys.executable, "-m", "pytest", *(str(TEST_DIR / f) for f in TEST_FILES), "-c", str(ini),
                   "--rootdir", str(TEST_DIR), "-q", "-p", "no:cacheprovider", "-p", "python_control_plugin",
                   "--dlqr-method", method, "--dlqr-record", str(record)]
        t0 = time.perf_counter()
        proc = subprocess.run(command, cwd=tmp, env={**os.environ, "PYTHONPATH": path}, capture_output=True,
                              text=True, timeout=timeout)
        seconds = time.perf_counter() - t0
        (out / f"{method}.log").write_text(proc.stdout + proc.stderr)
        if not record.exists():
            raise RuntimeError(f"pytest wrote no record for method {method!r} (exit {proc.returncode}): "
                               f"{(proc.stdout + proc.stderr).strip().splitlines()[-1:]}")
        tests = json.loads(record.read_text())["tests"]
    return {"tests": tests, "seconds": seconds, "exit_code": proc.returncode,
            "command": " ".join(command[1:]).replace(str(record), "<record>").replace(str(ini), "<empty ini>")}


def _qualified(module: str, name: str) -> str:
    return name if module == "builtins" else f"{module}.{name}"


def cause(test: dict) -> tuple[str, str]:
    """(category, cause) of a failed test."""
    unsatisfied = [r for r in test["raises"] if not r["satisfied"]]
    if unsatisfied:
        raises = unsatisfied[0]
        expected, got = " or ".join(raises["expected"]), raises["got"]
        if got is None:
            what = "nothing raised"
        else:
            where = "descriptorlqr" if got["from_wrapper"] else "the test"
            mismatch = "message did not match: " if "failure" in raises else ""
            what = f"{mismatch}{where} raised {_qualified(got['module'], got['type'])}: {got['message']}"
        return "expected exception not satisfied", f"expects {expected}; {what}"
    failure = test["failure"]
    name = _qualified(failure["module"], failure["type"])
    if failure["module"] == "descriptorlqr.errors" and failure["type"] in REFUSALS:
        return "refusal", f"{failure['type']}: {failure['message']}"
    if failure["type"] == "AssertionError":
        return "wrong number", failure["message"]
    where = "in descriptorlqr" if failure["from_wrapper"] else "in the test, on descriptorlqr's result"
    return "other exception", f"{name} ({where}): {failure['message']}"


def summarise(method: str, run: dict) -> dict:
    """Counts, causes and the tests expecting an exception of one method's run."""
    tests = run["tests"]
    counts = collections.Counter(t["outcome"] for t in tests.values())
    causes: dict[tuple[str, str], list[str]] = collections.defaultdict(list)
    for nodeid, test in sorted(tests.items()):
        if test["outcome"] == "failed":
            test["category"], test["cause"] = cause(test)
            causes[test["category"], test["cause"]].append(nodeid)
    expecting = {nodeid: {"expected": sorted({e for r in t["raises"] for e in r["expected"]}),
                          "contexts": len(t["raises"]), "satisfied": sum(r["satisfied"] for r in t["raises"])}
                 for nodeid, t in sorted(tests.items()) if t["raises"]}
    return {"method": method, "seconds": run["seconds"], "pytest_exit_code": run["exit_code"],
            "command": run["command"], "called_a_wrapper": len(tests),
            "outcomes": {o: counts[o] for o in ("passed", "failed", "skipped", "xfailed")},
            "by_category": {c: sum(len(v) for (cat, _), v in causes.items() if cat == c) for c in CATEGORIES},
            "causes": [{"category": c, "cause": text, "count": len(ids), "example": ids[0], "tests": ids}
                       for (c, text), ids in sorted(causes.items(), key=lambda kv: (-len(kv[1]), kv[0]))],
            "expecting_an_exception": expecting, "tests": tests}


def call_form(call: dict) -> str:
    """``lqr(StateSpace, ndarray, ndarray; method)``: the positional argument types and the keywords of a call."""
    keywords = f"; {', '.join(call['kwargs'])}" if call["kwargs"] else ""
    return f"{call['function']}({', '.join(call['args'])}{keywords})"


def markdown(results: list[dict], meta: dict) -> str:
    """The summary table, each method's causes, the tests that expect an exception and the call forms."""
    lines = [f"python-control {control.__version__}'s {', '.join(TEST_FILES)} with lqr/lqe/care from "
             f"descriptorlqr {descriptorlqr.__version__} (commit {meta['commit']}, {meta['date']}); only the "
             "tests that called lqr, lqe or care count.", "",
             "| method | called a wrapper | passed | failed | skipped | xfailed | refusal | wrong number "
             "| other exception | expected exception not satisfied | time [s] |", "|" + "---|" * 11]
    for r in results:
        o, c = r["outcomes"], r["by_category"]
        lines.append(f"| {r['method']} | {r['called_a_wrapper']} | {o['passed']} | {o['failed']} | {o['skipped']} "
                     f"| {o['xfailed']} | " + " | ".join(str(c[k]) for k in CATEGORIES) + f" | {r['seconds']:.1f} |")
    for r in results:
        lines += ["", f"Failures of method={r['method']!r} by cause:", "", "| count | category | cause | example |",
                  "|---|---|---|---|"]
        lines += [f"| {c['count']} | {c['category']} | {c['cause'].replace('|', '/')} | `{c['example']}` |"
                  for c in r["causes"]]
    nodeids = sorted(set().union(*(r["expecting_an_exception"] for r in results)))
    lines += ["", "Tests with a `pytest.raises` around a wrapper call: contexts satisfied / contexts, per method.",
              "", "| test | expects | " + " | ".join(r["method"] for r in results) + " |",
              "|" + "---|" * (2 + len(results))]
    for nodeid in nodeids:
        seen = [r["expecting_an_exception"].get(nodeid) for r in results]
        expected = next(s["expected"] for s in seen if s)
        lines.append(f"| `{nodeid}` | {', '.join(expected)} | "
                     + " | ".join(f"{s['satisfied']}/{s['contexts']}" if s else "-" for s in seen) + " |")
    forms = collections.defaultdict(set)
    for r in results:
        for nodeid, test in r["tests"].items():
            for call in test["calls"]:
                forms[call_form(call)].add(nodeid)
    lines += ["", "Call forms of the wrappers (positional argument types; keywords), all methods:", "",
              "| tests | call | example |", "|---|---|---|"]
    lines += [f"| {len(ids)} | `{form}` | `{min(ids)}` |"
              for form, ids in sorted(forms.items(), key=lambda kv: (-len(kv[1]), kv[0]))]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds a method's pytest run may take")
    ap.add_argument("--out", type=Path, default=Path("out/python_control_tests"))
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {**provenance(), "control": control.__version__, "descriptorlqr": descriptorlqr.__file__}
    results = []
    for method in args.methods:
        result = summarise(method, run_tests(method, args.out, args.timeout))
        (args.out / f"{method}.json").write_text(json.dumps({"provenance": meta, **result}, indent=1))
        print(f"method={method!r}: {result['called_a_wrapper']} tests called a wrapper, "
              f"{result['outcomes']['passed']} passed ({result['seconds']:.1f} s)", flush=True)
        results.append(result)
    text = markdown(results, meta)
    (args.out / "summary.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
