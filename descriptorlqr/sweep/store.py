"""The sweep file: loaded to resume (or refused when it is another sweep's), written atomically, with
the ``K`` files beside it and each call's provenance.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import re
import socket
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

from .._version import __version__
from .rows import _jsonable, _message, _now
from .tasks import SweepGrid, SweepTask

#: Where :func:`run_sweep` and ``descriptorlqr sweep`` write when not told.
DEFAULT_OUT = Path("out/sweep/sweep.json")
#: The ``format`` entry of a sweep file; a file without it is not resumed.
FORMAT = "descriptorlqr-sweep/1"


def _mismatch(path: Path, foreign: list[str], rows: dict, tasks: list[SweepTask]) -> str:
    """The error for a file holding rows that are not tasks of this sweep: which fields differ."""
    theirs = rows[foreign[0]].get("params", {})
    ours = [t.params() for t in tasks]
    differ = [name for name in ("model", "level", "Re", "lam", "method", "tol", "backend", "options")
              if all(p[name] != theirs.get(name) for p in ours)]
    what = f"differ from this sweep's in {', '.join(differ)}" if differ else "are combinations this sweep does not have"
    return (f"{path} holds {len(foreign)} row(s) that are not in this sweep (e.g. {foreign[0]!r}), whose parameters "
            f"{what}. A sweep file only grows (resume it, or add points): choose another output file, or delete "
            "this one to start again")


def _load(path: Path, tasks: list[SweepTask]) -> dict:
    """The sweep file's content to resume, or a new one; refuses a file that is not this sweep's."""
    if not path.exists():
        return {"format": FORMAT, "runs": [], "rows": {}}
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot resume from {path}: {_message(exc)}; move it away or choose another output file") \
            from None
    if not isinstance(data, dict) or data.get("format") != FORMAT or not isinstance(data.get("rows"), dict):
        raise ValueError(f"{path} is not a sweep file (format {FORMAT!r}); move it away or choose another output file")
    keys = {t.key for t in tasks}
    foreign = [k for k in data["rows"] if k not in keys]
    if foreign:
        raise ValueError(_mismatch(path, foreign, data["rows"], tasks))
    for key, row in data["rows"].items():
        if (problem := _kept_row_problem(row)) is not None:
            raise ValueError(f"{path}: row {key!r} {problem}, so it cannot be kept (the file was edited or written by "
                             "another program); delete the row (or the file) to run it again")
    return data


#: What a finished ("ok") row must hold to be kept and shown: field → the types it may have.
_KEPT_FIELDS = {"converged": (bool,), "K_norm": (int, float), "seconds": (dict,), "attempt": (int,),
                "worker": (dict, type(None)), "history": (dict,)}


def _kept_row_problem(row) -> str | None:
    """What is wrong with a row of a sweep file that would be kept (``None``: nothing, or not a finished row)."""
    if not isinstance(row, dict):
        return f"is a {type(row).__name__}, not a row"
    if row.get("status") != "ok":
        return None
    for name, types in _KEPT_FIELDS.items():
        if name not in row:
            return f"is marked 'ok' but has no {name!r}"
        if not isinstance(row[name], types) or (types != (bool,) and isinstance(row[name], bool)):
            return f"has {name!r} of type {type(row[name]).__name__}"
    residual = row["history"].get("certified_residual", "missing")
    if residual is not None and (isinstance(residual, bool) or not isinstance(residual, (int, float))):
        return "has no certified residual in its history"
    return None


def _write(path: Path, data: dict) -> None:
    """Write the sweep file atomically: a killed sweep leaves the previous file, never half of one."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(data, indent=1, allow_nan=False))
        os.replace(tmp, path)
    except OSError as exc:
        raise OSError(f"cannot write the sweep file {path}: {exc.strerror or exc}") from None


def _K_file(path: Path, key: str) -> Path:
    """Where ``K`` of a row goes: ``<sweep file stem>_K/<key, file-safe>-<hash of key>.npy``."""
    safe = re.sub(r"[^A-Za-z0-9.=+-]+", "_", key)[:150]
    return Path(f"{path.stem}_K") / f"{safe}-{hashlib.sha1(key.encode()).hexdigest()[:8]}.npy"


def _git_commit() -> dict:
    """Commit of the package's checkout and whether it has uncommitted changes (None outside git)."""
    def git(*args):
        return subprocess.run(["git", *args], capture_output=True, text=True, timeout=10,
                              cwd=Path(__file__).parent).stdout.strip()
    try:
        commit = git("rev-parse", "HEAD")
        return {"commit": commit or None, "dirty": bool(git("status", "--porcelain")) if commit else None}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def _provenance(tasks, mode: str, isolate: bool, note: Mapping | None) -> dict:
    return {"started": _now(), "finished": None, "seconds": None, "version": __version__, **_git_commit(),
            "python": platform.python_version(), "platform": platform.platform(), "host": socket.gethostname(),
            "cores": os.cpu_count(), "command": list(sys.argv), "mode": mode, "isolate": isolate,
            "grid": tasks.describe() if isinstance(tasks, SweepGrid) else None, "workers": {},
            "note": _jsonable(dict(note or {}))}


def _check_writable(path: Path) -> None:
    probe = path.with_name(path.name + ".tmp")
    _write(probe, {})
    probe.unlink()

