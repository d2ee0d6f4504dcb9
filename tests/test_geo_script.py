"""Geometry files read as data: acting .geo commands refused, gmsh kept away from the user's configuration."""

from pathlib import Path

import pytest

from descriptorlqr.errors import ControlArgument
from descriptorlqr.flows.builder import FlowSetup, Parabolic, build_flow_model
from descriptorlqr.flows.geo_script import check_geo_script
from descriptorlqr.flows.mesh import mesh_from_gmsh

SQUARE = """Point(1) = {0, 0, 0, 0.5}; Point(2) = {1, 0, 0, 0.5}; Point(3) = {1, 1, 0, 0.5}; Point(4) = {0, 1, 0, 0.5};
Line(1) = {1, 2}; Line(2) = {2, 3}; Line(3) = {3, 4}; Line(4) = {4, 1};
Curve Loop(1) = {1, 2, 3, 4}; Plane Surface(1) = {1};
Physical Curve("walls") = {1, 2, 3, 4}; Physical Surface("fluid") = {1};
"""


def _geo(tmp_path: Path, text: str, name: str = "g.geo") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(("text", "match"), [
    ('SystemCall "touch x";', "line 1: 'SystemCall' runs a shell command"),
    ('x = 1;\nNonBlockingSystemCall StrCat("to", "uch x");', "line 2: 'NonBlockingSystemCall'"),
    ('Printf("%g", 1) >> "log.txt";', "'Printf' writes into a file"),
    ('Printf("%g", (1 + 2)) > StrCat("a", "b");', "'Printf' writes into a file"),
    ('Solver.Executable0 = "ls"; OnelabRun("x");', "the option 'Solver.Executable0'"),
    ("General.SaveOptions = 1;", "the option 'General.SaveOptions'"),
    ('Save "out.msh";', "'Save' writes a file"),
    ('DeleteFile "important";', "'DeleteFile' deletes a file"),
    ("Exit;", "'Exit' ends the calling process"),
    ('Include StrCat("a", ".geo");', "'Include' of a file whose name is not a string literal"),
    ('Merge "run.py";', "'Merge' of 'run.py', which is neither"),
])
def test_acting_commands_are_refused_by_file_line_and_name(tmp_path, text, match):
    path = _geo(tmp_path, text)
    with pytest.raises(ControlArgument, match=match) as info:
        check_geo_script(path)
    assert str(path) in str(info.value) and "trusted=True" in str(info.value)


def test_comments_strings_and_console_printf_are_only_text(tmp_path):
    text = ('// SystemCall "in a line comment";\n/* Exit;\n Save "x"; */\n'
            'Printf("SystemCall %g", 1);\nGeometry.Tolerance = 1e-8;\nMerge "mesh.msh";\n' + SQUARE)
    check_geo_script(_geo(tmp_path, text))


def test_an_included_script_is_checked_in_turn(tmp_path):
    _geo(tmp_path, 'SystemCall "touch x";', "inner.geo")
    _geo(tmp_path, 'Include "inner.geo";', "middle.geo")
    _geo(tmp_path, 'Include "middle.geo";', "loop.geo")  # a cycle is followed once
    _geo(tmp_path, 'Include "loop.geo"; Include "outer.geo";', "outer.geo")
    with pytest.raises(ControlArgument, match="inner.geo', line 1: 'SystemCall'"):
        check_geo_script(tmp_path / "outer.geo")


def test_a_shell_command_in_a_geo_file_is_not_run_unless_trusted(tmp_path):
    marker = tmp_path / "ran"
    path = _geo(tmp_path, f'SystemCall "touch {marker}";\n' + SQUARE)
    setup = FlowSetup(path, inflow={}, walls=("walls",), controls={"walls": Parabolic()})
    with pytest.raises(ControlArgument, match="'SystemCall' runs a shell command"):
        build_flow_model(setup, 10.0)
    assert not marker.exists()
    assert mesh_from_gmsh(path, trusted=True).mesh.nelements > 0
    assert marker.exists()


def test_gmsh_neither_reads_nor_rewrites_the_users_configuration(tmp_path, monkeypatch):
    home = tmp_path / "home"
    prefs = home / ".fltk" / "fltk.org" / "fltk.prefs"
    prefs.parent.mkdir(parents=True)
    prefs.write_text("; the user's own preferences\n")
    (home / ".gmsh-options").write_text("Mesh.MeshSizeMax = 0.01;\n")
    monkeypatch.setenv("HOME", str(home))
    path = _geo(tmp_path, SQUARE)
    assert mesh_from_gmsh(path).mesh.nelements < 100  # 0.01 from the options file would give ~20,000
    assert prefs.read_text() == "; the user's own preferences\n"
    assert sorted(p.name for p in home.iterdir()) == [".fltk", ".gmsh-options"]


def test_unreadable_files_name_the_file_and_gmsh_reason(tmp_path, write_msh):
    with pytest.raises(ControlArgument, match=r"syn.geo': gmsh cannot read or mesh it: .*syntax error"):
        mesh_from_gmsh(_geo(tmp_path, "Point(1) = {0, 0, 0;\n", "syn.geo"))
    text = write_msh(_geo(tmp_path, SQUARE), tmp_path / "full.msh").read_text()
    half = _geo(tmp_path, text[: len(text) // 2], "half.msh")
    with pytest.raises(ControlArgument, match="half.msh': gmsh cannot read or mesh it: Could not read"):
        mesh_from_gmsh(half)
