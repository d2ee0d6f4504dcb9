"""Every public function, method and class of the API reference has the numpydoc sections it needs.

The same rule as the ``make docs`` build (numpydoc's validation, see ``docs/conf.py``), checked
with the standard library so that ``make test`` keeps it without numpydoc installed: a function
that takes arguments documents them (Parameters), one that returns a value says what (Returns),
one that raises says what (Raises), and every one shows its use (Examples).  A Raises section
exists where something is raised: one is required where the function's own body has a ``raise``,
and a section that lists nothing (``None``) is refused.  Classes document their constructor the
same way.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import textwrap
from pathlib import Path

import pytest

import descriptorlqr

#: The public API of the reference (``docs/api.rst``): the top level, the result classes and the
#: simulation functions listed one by one, and the public modules (each with its ``__all__``).
MEMBERS = ("descriptorlqr.equations.results.LQRResult", "descriptorlqr.equations.results.LQRHistory",
                  "descriptorlqr.flows.simulate.SimulationResult", "descriptorlqr.flows.simulate.simulate",
                  "descriptorlqr.flows.simulate.initial_perturbation",
                  "descriptorlqr.flows.simulate.convective_step_limit")
MODULES = ("descriptorlqr.synthetic", "descriptorlqr.closed_loop", "descriptorlqr.plotting", "descriptorlqr.io",
           "descriptorlqr.flows.export", "descriptorlqr.flows.mesh", "descriptorlqr.flows.geo_script",
           "descriptorlqr.flows.cylinder",
           "descriptorlqr.flows.von_karman", "descriptorlqr.flows.stability", "descriptorlqr.flows.catalog",
           "descriptorlqr.flows.drawing", "descriptorlqr.sweep", "descriptorlqr.lti",
           "descriptorlqr.interop")
API_RST = Path(__file__).resolve().parents[1] / "docs" / "api.rst"


def _resolve(dotted: str):
    module, _, name = dotted.rpartition(".")
    return getattr(importlib.import_module(module), name)


def _public_objects() -> dict:
    """``{qualified name: object}`` of every documented function and class."""
    objects = {f"descriptorlqr.{name}": getattr(descriptorlqr, name) for name in descriptorlqr.__all__}
    objects.update({dotted: _resolve(dotted) for dotted in MEMBERS})
    for module in MODULES:
        mod = importlib.import_module(module)
        objects.update({f"{module}.{name}": getattr(mod, name) for name in mod.__all__})
    seen, out = set(), {}
    for name, obj in objects.items():  # descriptorlqr.io's functions are top-level names too: once
        if (inspect.isfunction(obj) or inspect.isclass(obj)) and id(obj) not in seen:
            seen.add(id(obj))
            out[name] = obj
    return out


def _targets() -> list:
    """``(name, object, kind)`` for each function, class and method defined by a documented class."""
    out = []
    for name, obj in sorted(_public_objects().items()):
        if inspect.isfunction(obj):
            out.append((name, obj, "function"))
            continue
        out.append((name, obj, "class"))
        for attr, value in vars(obj).items():
            if attr.startswith("_"):
                continue
            func = value.__func__ if isinstance(value, classmethod | staticmethod) else value
            if inspect.isfunction(func):
                out.append((f"{name}.{attr}", func, "method"))
    return out


def sections(doc: str | None) -> set[str]:
    """Titles of the numpydoc sections of a docstring: a line underlined by as many dashes."""
    lines = inspect.cleandoc(doc or "").splitlines()
    return {a.strip() for a, b in zip(lines, lines[1:], strict=False)
            if a.strip() and set(b.strip()) == {"-"} and len(b.strip()) == len(a.strip())}


def _takes_arguments(func) -> bool:
    try:
        params = list(inspect.signature(func).parameters)
    except ValueError:  # an exception class with the constructor of its builtin base
        return False
    return bool(params[1:] if params and params[0] in ("self", "cls") else params)


def _own_nodes(func):
    """The AST nodes of the function's own body, without those of nested functions and classes."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(inspect.unwrap(func))))
    todo = list(ast.iter_child_nodes(tree.body[0]))
    while todo:
        node = todo.pop()
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda | ast.ClassDef):
            continue
        yield node
        todo.extend(ast.iter_child_nodes(node))


def _returns_value(func) -> bool:
    """Whether the function's own body (not a nested one) has ``return <value>``."""
    return any(isinstance(node, ast.Return) and node.value is not None
               and not (isinstance(node.value, ast.Constant) and node.value.value is None)
               for node in _own_nodes(func))


def _raises(func) -> bool:
    """Whether the function's own body (not a nested one) has a ``raise`` statement."""
    return any(isinstance(node, ast.Raise) for node in _own_nodes(func))


def required_sections(obj, kind: str) -> set[str]:
    """The sections ``obj`` must have."""
    if kind == "class":
        need = {"Examples"}
        if _takes_arguments(obj):
            need.add("Parameters")
        own_init = "__init__" in vars(obj) and not dataclasses.is_dataclass(obj)
        if own_init and not issubclass(obj, BaseException) and _raises(obj.__init__):
            need.add("Raises")
        return need
    need = {"Examples"}
    if _takes_arguments(obj):
        need.add("Parameters")
    if _returns_value(obj):
        need.add("Returns")
    if _raises(obj):
        need.add("Raises")
    return need


def empty_raises(doc: str | None) -> bool:
    """Whether the docstring has a Raises section that names no exception (``None``)."""
    lines = inspect.cleandoc(doc or "").splitlines()
    return any(a.strip() == "Raises" and set(b.strip()) == {"-"} and c.strip() == "None"
               for a, b, c in zip(lines, lines[1:], lines[2:], strict=False))


TARGETS = _targets()


@pytest.mark.parametrize(("name", "obj", "kind"), TARGETS, ids=[t[0] for t in TARGETS])
def test_docstring_has_the_numpydoc_sections(name, obj, kind):
    missing = required_sections(obj, kind) - sections(obj.__doc__)
    assert not missing, f"{name}: the docstring lacks the section(s) {sorted(missing)}"
    assert not empty_raises(obj.__doc__), f"{name}: a Raises section that lists no exception"


def test_the_reference_lists_every_public_name():
    text = API_RST.read_text()
    listed = {line.strip().lstrip("~") for line in text.splitlines()}
    missing = [name for name in descriptorlqr.__all__ if name not in listed]
    missing += [dotted for dotted in MEMBERS if dotted.removeprefix("descriptorlqr.") not in listed]
    missing += [module for module in MODULES if module.removeprefix("descriptorlqr.") not in listed]
    assert not missing, f"docs/api.rst does not list {missing}"


def test_the_section_parser():
    doc = """Summary.

    Parameters
    ----------
    x : int
        Not a title.
    Returns
    -----
    """
    assert sections(doc) == {"Parameters"}
    assert empty_raises("Summary.\n\nRaises\n------\nNone\n    It computes.\n")
    assert not empty_raises("Summary.\n\nRaises\n------\nValueError\n    If it fails.\n")
