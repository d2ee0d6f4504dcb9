"""The examples of docs/guide.md are kept true: the runnable ones run, the others compile, names exist.

A ```python block is *runnable* when the line just before its opening fence is
``<!-- runnable -->`` (invisible when the Markdown is rendered).  The runnable blocks are
executed in the order of the guide, in one namespace, in a scratch folder (``tmp_path``: the
guide's relative paths such as ``out/guide/K.mtx`` land there) with ``MPLBACKEND=Agg``.  Only
small things may be runnable: systems from ``descriptorlqr.synthetic`` and level 0 of
``von_karman``; blocks that need a larger level stay unmarked and are only compiled.
Tracebacks give the guide's own line numbers.
"""

from __future__ import annotations

import importlib
import inspect
import re
from pathlib import Path

import pytest

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "guide.md"
RUNNABLE = "<!-- runnable -->"
FENCE = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def python_blocks() -> list[tuple[int, bool, str]]:
    """``(first code line, runnable, code)`` of every ```python block of the guide."""
    text = GUIDE.read_text(encoding="utf-8")
    blocks = []
    for m in FENCE.finditer(text):
        previous = text[: m.start()].rstrip("\n").rsplit("\n", 1)[-1].strip()
        first_line = text.count("\n", 0, m.start(1)) + 1
        blocks.append((first_line, previous == RUNNABLE, m.group(1)))
    return blocks


def _compiled(first_line: int, code: str):
    # padded so that line numbers in tracebacks are the guide's
    return compile("\n" * (first_line - 1) + code, str(GUIDE), "exec")


def test_the_guide_has_runnable_examples():
    blocks = python_blocks()
    assert sum(runnable for _, runnable, _ in blocks) >= 8, "the runnable marker was lost"
    markers = sum(line.strip() == RUNNABLE for line in GUIDE.read_text(encoding="utf-8").splitlines())
    assert markers == sum(runnable for _, runnable, _ in blocks), \
        f"a {RUNNABLE} line that is not directly followed by a ```python block"


def test_runnable_examples_run_in_order(tmp_path, monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "guide"}
    for first_line, runnable, code in python_blocks():
        if runnable:
            exec(_compiled(first_line, code), namespace)
    written = {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()}
    assert {"out/guide/spectrum.png", "out/guide/K.mtx", "out/guide/run.npz", "out/guide/index2.npz"} <= written


@pytest.mark.parametrize("first_line", [line for line, runnable, _ in python_blocks() if not runnable])
def test_other_examples_compile(first_line):
    code = next(c for line, _, c in python_blocks() if line == first_line)
    _compiled(first_line, code)


def _resolve(dotted: str):
    """The object a dotted ``descriptorlqr...`` name denotes (longest importable module, then attributes)."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for name in parts[cut:]:
            obj = getattr(obj, name)
        return obj
    raise ModuleNotFoundError(dotted)


def test_names_in_the_guide_exist():
    import descriptorlqr as dl
    from descriptorlqr.equations.api import lqr
    from descriptorlqr.equations.results import LQRHistory
    from descriptorlqr.synthetic import random_index2

    text = GUIDE.read_text(encoding="utf-8")
    for dotted in sorted(set(re.findall(r"\bdescriptorlqr(?:\.\w+)+", text))):
        _resolve(dotted)
    for name in sorted(set(re.findall(r"\bdl\.(\w+)", text))):
        assert hasattr(dl, name), f"dl.{name}"
    sys = random_index2(20, 4, seed=0)
    for name in sorted(set(re.findall(r"\bsys\.(\w+)", text))):
        assert hasattr(sys, name), f"sys.{name}"
    history = LQRHistory()
    for name in sorted(set(re.findall(r"\bhistory\.(\w+)", text))):
        assert hasattr(history, name), f"history.{name}"
    # the options table of section 5: every option is an argument of lqr
    options = set(re.findall(r"^\| `(\w+)` \|", text, re.M))
    known = set(inspect.signature(lqr).parameters)
    assert len(options) >= 15 and options <= known, sorted(options - known)
