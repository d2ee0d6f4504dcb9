"""The layers of docs/architecture.md, checked on the source: who may import whom, and no import cycle."""

import ast
import pathlib

import descriptorlqr

ROOT = pathlib.Path(descriptorlqr.__file__).parent

#: Layer of each module or subpackage, lowest first; a module may import only from its own layer or below.
LAYERS = [
    {"_version", "choices", "errors", "validation", "progress", "checkpoint", "operators", "linalg"},
    {"spectrum", "rational_krylov", "lti"},
    {"equations"},
    {"system", "compensator", "interop"},
    {"synthetic", "hard_systems", "io", "flows"},
    {"closed_loop", "output_feedback", "plotting", "report", "sweep", "cli"},
]


def _layer(module: str) -> int:
    head = module.split(".")[0]
    return next(i for i, layer in enumerate(LAYERS) if head in layer)


def _imports(path: pathlib.Path, top_level_only: bool):
    """Package modules imported by ``path`` (relative to the package, e.g. ``equations.api``)."""
    here = path.relative_to(ROOT).with_suffix("").parts
    package = list(here[:-1]) if here[-1] != "__init__" else list(here[:-1])
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else ast.walk(tree)
    for node in nodes:
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package[:len(package) - node.level + 1]
            target = ".".join(base + ([node.module] if node.module else []))
            if target:
                yield target
            else:  # from . import name (the package's own modules)
                yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom | ast.Import) and not top_level_only:
            names = [node.module] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
            yield from (n.removeprefix("descriptorlqr.") for n in names if n and n.startswith("descriptorlqr."))


def _modules():
    for path in sorted(ROOT.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts != ("__init__",):
            yield ".".join(p for p in parts if p != "__init__"), path


def test_every_module_imports_only_from_its_layer_or_below():
    wrong = []
    for name, path in _modules():
        for target in _imports(path, top_level_only=False):
            if _layer(target) > _layer(name):
                wrong.append(f"{name} imports {target}")
    assert not wrong, wrong


def test_solvers_never_import_pde_code_and_linalg_never_imports_solvers():
    for name, path in _modules():
        targets = {t.split(".")[0] for t in _imports(path, top_level_only=False)}
        if name.startswith(("equations", "spectrum", "linalg", "operators")):
            assert "flows" not in targets and "system" not in targets, name
        if name.startswith("linalg"):
            assert "equations" not in targets and "spectrum" not in targets, name


def test_there_is_no_import_cycle():
    graph = {name: set(_imports(path, top_level_only=True)) for name, path in _modules()}
    graph = {m: {t for t in deps if t in graph and t != m} for m, deps in graph.items()}
    done, active, cycles = set(), [], []

    def visit(m):
        active.append(m)
        for t in graph[m]:
            if t in active:
                cycles.append(active[active.index(t):] + [t])
            elif t not in done:
                visit(t)
        active.pop()
        done.add(m)

    for m in graph:
        if m not in done:
            visit(m)
    assert not cycles, cycles


#: Factorisation routines of NumPy/SciPy that only ``linalg/`` may call (the flow code goes through it too).
FACTORISERS = {"splu", "spilu", "spsolve", "factorized", "lu_factor", "lu_solve", "cho_factor", "cho_solve"}


def test_only_linalg_factorises():
    wrong = []
    for name, path in _modules():
        if name.startswith("linalg"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            called = node.func if isinstance(node, ast.Call) else None
            attr = getattr(called, "attr", getattr(called, "id", None))
            if attr in FACTORISERS:
                wrong.append(f"{name}:{node.lineno} calls {attr}")
    assert not wrong, wrong
