"""The MPI environment's requirements follow the package's."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _lines(path: Path) -> set[str]:
    return {line.strip() for line in path.read_text().splitlines() if line.strip() and not line.startswith("#")}


def test_mpi_requirements_are_the_package_dependencies_without_slycot():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    wanted = {dep for dep in project["dependencies"] if not dep.startswith("slycot")}
    pytest_pin = {dep for dep in project["optional-dependencies"]["test"] if dep.startswith("pytest")}
    assert _lines(ROOT / "requirements" / "mpi.txt") == wanted | pytest_pin
    assert _lines(ROOT / "requirements" / "mpi-constraints.txt") == {"numpy<2"}
