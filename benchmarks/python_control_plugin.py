"""Pytest plugin of ``python_control_tests.py``: python-control's ``lqr``, ``lqe`` and ``care`` run descriptorlqr's.

Loaded with ``-p python_control_plugin --dlqr-method METHOD --dlqr-record FILE`` (this folder on
the path).  At ``pytest_configure``, before the test modules are imported, every attribute of a
loaded ``control`` module that is python-control's ``lqr``, ``lqe`` or ``care`` (``control.lqr``,
``control.statefbk.lqr``, ``control.mateqn.care``, ``control.stochsys.care``, ...) becomes a
wrapper that hands the same call to ``descriptorlqr.lqr``/``lqe``/``care``, adding
``method=METHOD`` when the call names no ``method`` (descriptorlqr's own calls of python-control
inside a wrapper reach the originals).  After collection the test modules are
checked to hold no original.  ``pytest.raises`` is wrapped to note, around wrapper calls, which
exception a test expects and whether it got it.

``FILE`` receives one JSON record per test that called a wrapper: its outcome, the wrapper calls
(argument types), the exception that failed it and whether a wrapper raised it, and its
``pytest.raises`` contexts.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import control
import pytest

import descriptorlqr

WRAPPED = ("lqr", "lqe", "care")

#: The run's method, set from ``--dlqr-method``.
METHOD: str | None = None
#: nodeid -> record of the tests that called a wrapper.
RECORDS: dict[str, dict] = {}
#: python-control's originals by name, found at ``pytest_configure``.
ORIGINALS: dict = {}
#: Exceptions raised by a wrapper (identity: did a test's failure come from descriptorlqr?).
RAISED_BY_WRAPPER: list[BaseException] = []
_current = {"nodeid": None, "calls": 0, "inside": False}


def _wrapper(name: str):
    def call(*args, **kwargs):
        if _current["inside"]:  # descriptorlqr's own use of python-control (its dense CARE) reaches the original
            return ORIGINALS[name](*args, **kwargs)
        record = RECORDS.setdefault(_current["nodeid"], {"calls": [], "raises": []})
        record["calls"].append({"function": name, "args": [type(a).__name__ for a in args],
                                "kwargs": {k: type(v).__name__ for k, v in kwargs.items()},
                                "method": kwargs.get("method", METHOD), "method_added": "method" not in kwargs})
        _current["calls"] += 1
        if "method" not in kwargs:
            kwargs["method"] = METHOD
        _current["inside"] = True
        try:
            return getattr(descriptorlqr, name)(*args, **kwargs)
        except BaseException as exc:
            RAISED_BY_WRAPPER.append(exc)
            raise
        finally:
            _current["inside"] = False

    call.__name__ = call.__qualname__ = name
    return call


def _first_line(exc: BaseException) -> str:
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return lines[0][:140] if lines else ""


def _exception(exc: BaseException) -> dict:
    cls = type(exc)
    return {"type": cls.__name__, "module": cls.__module__, "message": _first_line(exc),
            "from_wrapper": any(exc is e for e in RAISED_BY_WRAPPER)}


class _RaisesProbe:
    """``pytest.raises(...)`` as a context, noting its outcome when a wrapper ran inside it."""

    def __init__(self, context, expected):
        self.context, self.expected, self.calls_before = context, expected, 0

    def __enter__(self):
        self.calls_before = _current["calls"]
        return self.context.__enter__()

    def __exit__(self, cls, exc, tb):
        note = None
        if _current["calls"] > self.calls_before:
            expected = self.expected if isinstance(self.expected, tuple) else (self.expected,)
            note = {"expected": [e.__name__ if e.__module__ == "builtins" else f"{e.__module__}.{e.__name__}"
                                 for e in expected],
                    "got": None if exc is None else _exception(exc)}
            RECORDS[_current["nodeid"]]["raises"].append(note)
        try:
            satisfied = self.context.__exit__(cls, exc, tb)
        except BaseException as failure:  # pytest's "DID NOT RAISE" or a message that does not match
            if note is not None:
                note.update(satisfied=False, failure=_first_line(failure))
            raise
        if note is not None:
            note["satisfied"] = bool(satisfied)
        return satisfied


def pytest_addoption(parser):
    group = parser.getgroup("descriptorlqr", "python-control's lqr/lqe/care through descriptorlqr")
    group.addoption("--dlqr-method", required=True, help="method added to calls that name none")
    group.addoption("--dlqr-record", required=True, help="JSON file of the tests that called a wrapper")


def _original_name(value) -> str | None:
    return next((name for name, original in ORIGINALS.items() if value is original), None)


def pytest_configure(config):
    global METHOD
    METHOD = config.getoption("--dlqr-method")
    ORIGINALS.update({name: getattr(control, name) for name in WRAPPED})
    wrappers = {name: _wrapper(name) for name in WRAPPED}
    for module_name, module in list(sys.modules.items()):
        if module_name == "control" or module_name.startswith("control."):
            for attr, value in list(vars(module).items()):
                name = _original_name(value)
                if name is not None:
                    setattr(module, attr, wrappers[name])
    raises = pytest.raises

    def probed_raises(expected, *args, **kwargs):
        context = raises(expected, *args, **kwargs)
        return context if args else _RaisesProbe(context, expected)

    pytest.raises = probed_raises


def pytest_collection_modifyitems(session, config, items):
    """Refuse to run when a test module still holds an original (an alias imported around the patch)."""
    modules = {item.module for item in items if getattr(item, "module", None) is not None}
    left = [f"{m.__name__}.{attr}" for m in modules for attr, value in vars(m).items()
            if _original_name(value) is not None]
    if left:
        raise pytest.UsageError(f"python-control's originals not replaced: {left}")


def pytest_runtest_logstart(nodeid, location):
    _current["nodeid"] = nodeid


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    record = RECORDS.get(item.nodeid)
    if record is not None:
        phases = record.setdefault("phases", {})
        phases[call.when] = "xfailed" if hasattr(report, "wasxfail") else report.outcome
        if report.failed and call.excinfo is not None and "failure" not in record:
            record["failure"] = {"when": call.when, **_exception(call.excinfo.value)}
    return report


def pytest_sessionfinish(session, exitstatus):
    for record in RECORDS.values():
        outcomes = set(record.get("phases", {}).values())
        record["outcome"] = next((o for o in ("failed", "xfailed", "skipped") if o in outcomes), "passed")
    path = Path(session.config.getoption("--dlqr-record"))
    path.write_text(json.dumps({"method": METHOD, "tests": RECORDS}, indent=1))
