"""A ``.geo`` file read as data: the commands with which gmsh would act outside the geometry refused.

gmsh's ``.geo`` language is a scripting language: ``SystemCall`` runs a shell command while the
file is read, ``Printf(...) > "file"``, ``Save`` and ``Print`` write files, ``DeleteFile`` removes
them, ``Exit`` ends the calling process, ``Solver.*`` options and ``OnelabRun`` start programs.
:func:`check_geo_script` reads the file the way gmsh's scanner does (comments and string literals
apart), follows ``Include`` and ``Merge`` of scripts whose names are string literals, and refuses
any of these commands by file, line and name before gmsh sees the file.
"""

from __future__ import annotations

import re
from pathlib import Path

from ..errors import ControlArgument

__all__ = ["check_geo_script"]

#: Commands that run programs, write, move or delete files, or end the process.
ACTING_COMMANDS = {
    "SystemCall": "runs a shell command", "NonBlockingSystemCall": "runs a shell command",
    "OnelabRun": "starts a program", "Exit": "ends the calling process",
    "CreateDir": "creates a folder", "DeleteFile": "deletes a file", "RenameFile": "renames a file",
    "Save": "writes a file", "Print": "writes a file",
}
#: Commands that read another file; scripts among them are checked in turn.
READING_COMMANDS = ("Include", "Merge", "MergeWithBoundingBox")
#: Files gmsh reads with the same script parser (checked like the ``.geo`` file itself).
SCRIPT_SUFFIXES = (".geo", ".pos")
#: Files gmsh reads as data (meshes and CAD).
DATA_SUFFIXES = (".msh", ".step", ".stp", ".brep", ".iges", ".igs", ".stl", ".med", ".unv", ".vtk")
#: Option prefixes that make gmsh start programs or write its configuration files.
_ACTING_OPTIONS = re.compile(r"Solver\.\w+|General\.(Save\w*|\w*FileName\w*)")

_TOKEN = re.compile(r'(?P<comment>//[^\n]*|/\*.*?\*/)|(?P<string>"(?:\\.|[^"\\\n])*")'
                    r"|(?P<option>[A-Za-z_]\w*\.\w+)|(?P<word>[A-Za-z_]\w*)|(?P<other>>>|[()>;])", re.DOTALL)


def check_geo_script(path: str | Path) -> None:
    """Refuse a ``.geo`` file (or a script it includes) that would act outside the geometry.

    Parameters
    ----------
    path : str or path
        The ``.geo`` (or ``.pos``) file.

    Returns
    -------
    None
        The file (and every script it includes or merges) only describes geometry and mesh.

    Raises
    ------
    ControlArgument
        Naming the file, the line and the command: a command that runs a program, writes,
        renames or deletes a file or ends the process; ``Printf`` into a file; a ``Solver.*``
        or ``General.Save*`` option; an ``Include``/``Merge`` whose file name is not a string
        literal, or of a file that is neither a script nor mesh/CAD data.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> geo = pathlib.Path(tempfile.mkdtemp()) / "square.geo"
    >>> _ = geo.write_text('Point(1) = {0, 0, 0}; // SystemCall in a comment is only text\\n'
    ...                    'SystemCall "touch x";\\n')
    >>> check_geo_script(geo)
    Traceback (most recent call last):
    ...
    descriptorlqr.errors.ControlArgument: source ...square.geo', line 2: 'SystemCall' runs a shell command. ...
    """
    _check_script(Path(path).resolve(), frozenset())


def _check_script(path: Path, seen: frozenset) -> None:
    if path in seen:
        return
    try:
        text = path.read_text(errors="replace")
    except OSError as exc:
        raise ControlArgument(f"source {str(path)!r}: cannot be read ({exc.strerror})") from None
    tokens = [(m.lastgroup, m.group(), text.count("\n", 0, m.start()) + 1)
              for m in _TOKEN.finditer(text) if m.lastgroup != "comment"]
    for i, (kind, value, line) in enumerate(tokens):
        where = f"source {str(path)!r}, line {line}"
        if kind == "word" and value in ACTING_COMMANDS:
            _refuse(where, f"{value!r} {ACTING_COMMANDS[value]}")
        elif kind == "option" and _ACTING_OPTIONS.fullmatch(value):
            _refuse(where, f"the option {value!r} makes gmsh start programs or write its configuration")
        elif kind == "word" and value == "Printf" and _writes_to_file(tokens, i):
            _refuse(where, "'Printf' writes into a file")
        elif kind == "word" and value in READING_COMMANDS:
            _check_read(where, value, tokens[i + 1:i + 2], path, seen | {path})


def _refuse(where: str, what: str) -> None:
    raise ControlArgument(f"{where}: {what}. A geometry file is read as data here: pass trusted=True to "
                          "mesh_from_gmsh (FlowSetup(trusted_source=True)) if you trust the file")


def _writes_to_file(tokens: list, start: int) -> bool:
    """Whether the ``Printf(...)`` at ``tokens[start]`` is followed by ``>`` or ``>>`` (into a file)."""
    depth = 0
    for _, value, _ in tokens[start + 1:]:
        if value == "(":
            depth += 1
        elif value == ")":
            depth -= 1
            if depth == 0:
                continue
        elif depth == 0:
            return value in (">", ">>")
    return False


def _check_read(where: str, command: str, following: list, path: Path, seen: frozenset) -> None:
    if not following or following[0][0] != "string":
        _refuse(where, f"{command!r} of a file whose name is not a string literal (it cannot be checked)")
    target = (path.parent / following[0][1][1:-1]).resolve()
    if target.suffix.lower() in SCRIPT_SUFFIXES:
        if target.is_file():
            _check_script(target, seen)
    elif target.suffix.lower() not in DATA_SUFFIXES:
        _refuse(where, f"{command!r} of {target.name!r}, which is neither a .geo script nor mesh or CAD data")
