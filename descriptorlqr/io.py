"""Matrix Market and ``.npz`` storage of descriptor systems, feedbacks and LQR results.

The Matrix Market layout is that of the paper's NAVIER matrices and M-M.E.S.S.:
``prefix + 'M.mtx'``, ``'A.mtx'``, ``'G.mtx'``, ``'B.mtx'``, ``'C.mtx'`` (and ``'K.mtx'``
for a feedback).  ``B`` may be stored dense (``n_v x n_r``) or sparse, ``C`` as ``n_a x n_v``.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
from pathlib import Path

import numpy as np
import scipy.io
import scipy.sparse as sp

from ._version import __version__
from .checkpoint import read_npz_arrays, write_atomically
from .equations.results import LQRHistory, LQRResult
from .errors import ControlArgument
from .interop import as_system
from .linalg.lowrank import LowRankFactor
from .system import DescriptorSystem

__all__ = ["save_mtx", "load_mtx", "save_npz", "load_npz", "save_feedback", "load_feedback", "save_result",
           "load_result"]

#: Written into every result file; :func:`load_result` refuses other formats.
RESULT_FORMAT = "descriptorlqr LQR result 1"
#: History fields stored as arrays (complex), not in the JSON metadata.
_HISTORY_ARRAYS = ("open_loop_unstable", "shifts")

_NAMES = ("M", "A", "G", "B", "C")


def _open_loop_only(sys: DescriptorSystem, writer: str) -> None:
    """Refuse a closed loop of ``sys.feedback``: the files hold the sparse matrices, not its low-rank part."""
    if sys.lowrank_update is not None:
        raise ControlArgument(f"{writer} writes the sparse matrices of a system, but sys is a closed loop "
                              f"(sys.feedback) with a low-rank part of rank {sys.lowrank_update[0].shape[1]} that the "
                              "files have no place for: save the open-loop system and the gain (save_feedback), "
                              "and close the loop again after loading")


def _path(prefix, name) -> Path:
    return Path(os.fspath(prefix) + f"{name}.mtx")


def save_mtx(sys: DescriptorSystem, prefix: str | os.PathLike) -> list[Path]:
    """Write ``M, A, G`` (sparse) and ``B, C`` (dense) as Matrix Market files ``prefix + 'X.mtx'``.

    Parameters
    ----------
    sys : DescriptorSystem or control.StateSpace
        The system (its ``D`` is not written: the layout has no file for it).
    prefix : str or path
        Path prefix of the five files (folders are created).

    Returns
    -------
    list of Path
        The files written, in the order ``M, A, G, B, C``.

    Raises
    ------
    ControlArgument
        If ``sys`` is a closed loop of :meth:`~descriptorlqr.system.DescriptorSystem.feedback`.
    OSError
        If a folder cannot be created or a file cannot be written.

    Examples
    --------
    >>> import tempfile
    >>> from descriptorlqr.synthetic import random_index2
    >>> [p.name for p in save_mtx(random_index2(20, 4), tempfile.mkdtemp() + "/sys_")]
    ['sys_M.mtx', 'sys_A.mtx', 'sys_G.mtx', 'sys_B.mtx', 'sys_C.mtx']
    """
    sys = as_system(sys)
    _open_loop_only(sys, "save_mtx")
    paths = []
    for name in _NAMES:
        path = _path(prefix, name)
        path.parent.mkdir(parents=True, exist_ok=True)
        mat = getattr(sys, name)
        scipy.io.mmwrite(str(path), mat if sp.issparse(mat) else np.asarray(mat), precision=17)
        paths.append(path)
    return paths


_MM_FORMATS = ("coordinate", "array")
_MM_FIELDS = {"real": 1, "double": 1, "integer": 1, "pattern": 0, "complex": 2}
_MM_SYMMETRIES = ("general", "symmetric", "skew-symmetric", "hermitian")


def _validate_mtx(path: Path, name: str) -> None:
    """Check a Matrix Market file completely before :func:`scipy.io.mmread` sees it.

    SciPy's reader crashes the interpreter (SIGSEGV) on a file cut inside a number and reads a
    number cut short in the middle of a file (``2.0e``) as ``2.0``: every header field, the
    count of entries, every index and every value is checked here, with numpy's parser, by the
    rules of the format: a file ends with a newline after its last entry (one cut inside its
    last number would parse), an ``integer`` field holds integers, and a ``symmetric``,
    ``hermitian`` (``skew-symmetric``) file lists only entries on or below (below) the diagonal
    of a square matrix.
    """
    def bad(why: str):
        return ControlArgument(f"{path} is not a valid Matrix Market file ({name}): {why}")

    try:
        with open(path, "rb") as fh:
            banner = fh.readline().decode("ascii", "replace").split()
            rest = fh.read()
    except OSError as exc:
        raise ControlArgument(f"{path} could not be read ({name}): {exc}") from None
    lines = rest.decode("ascii", "replace").splitlines()
    if len(banner) != 5 or banner[0].lower() != "%%matrixmarket" or banner[1].lower() != "matrix":
        raise bad("the first line is not a '%%MatrixMarket matrix ...' banner")
    fmt, field, symmetry = (b.lower() for b in banner[2:])
    if fmt not in _MM_FORMATS or field not in _MM_FIELDS or symmetry not in _MM_SYMMETRIES:
        raise bad(f"unknown format/field/symmetry {fmt!r} {field!r} {symmetry!r}")
    body = [(i, ln) for i, ln in enumerate(lines, 2) if ln.strip() and not ln.lstrip().startswith("%")]
    if not body:
        raise bad("the size line is missing")
    size_no, size = body[0]
    try:
        dims = [int(t) for t in size.split()]
    except ValueError:
        raise bad(f"line {size_no}: the size line {size.strip()!r} is not integers") from None
    if len(dims) != (3 if fmt == "coordinate" else 2) or min(dims) < 0:
        raise bad(f"line {size_no}: the size line {size.strip()!r} does not fit the {fmt} format")
    rows, cols = dims[:2]
    entries = body[1:]
    if fmt == "coordinate":
        expected, width = dims[2], 2 + _MM_FIELDS[field]
    else:
        expected = rows * cols if symmetry == "general" else (rows * (rows + 1) // 2 if symmetry != "skew-symmetric"
                                                             else rows * (rows - 1) // 2)
        width = _MM_FIELDS[field]
    if len(entries) != expected:
        raise bad(f"{len(entries)} entries where the size line announces {expected} (a truncated file?)")
    if symmetry != "general" and rows != cols:
        raise bad(f"a {symmetry} matrix must be square, the size line says {rows} x {cols}")
    if not entries:
        return
    if not rest.endswith(b"\n"):
        # every line of the format ends with a newline: a file cut inside its last number would
        # still parse (1.25e-03 cut to 1.25e-0 is 1000 times too large)
        raise bad(f"it does not end with a newline after its last entry (line {entries[-1][0]}: "
                  f"{entries[-1][1].strip()!r}): the file is cut short")
    text = "\n".join(ln for _, ln in entries)
    try:
        values = np.loadtxt(io.StringIO(text), dtype=float, ndmin=2)
    except ValueError as exc:
        raise bad(f"an entry is not a number ({exc})") from None
    if values.shape[1] != width:
        raise bad(f"entries have {values.shape[1]} fields, the {fmt} {field} format has {width}")
    if not np.all(np.isfinite(values)):
        raise bad("an entry is not finite (NaN or inf)")
    numbers = values[:, 2:] if fmt == "coordinate" else values
    if field == "integer" and np.any(numbers != np.round(numbers)):
        line = entries[int(np.flatnonzero(np.any(numbers != np.round(numbers), axis=1))[0])]
        raise bad(f"the header says 'integer', but line {line[0]} holds {line[1].strip()!r}")
    if fmt == "coordinate":
        idx = values[:, :2]
        if np.any(idx != np.round(idx)) or np.any(idx[:, 0] < 1) or np.any(idx[:, 0] > rows) \
                or np.any(idx[:, 1] < 1) or np.any(idx[:, 1] > cols):
            raise bad(f"a row or column index is not an integer in 1..{rows} / 1..{cols}")
        # a symmetric (hermitian) file lists the lower triangle only, a skew-symmetric one below the
        # diagonal: an entry above it would be added a second time by the reader
        wrong = idx[:, 0] < idx[:, 1] if symmetry in ("symmetric", "hermitian") else \
            idx[:, 0] <= idx[:, 1] if symmetry == "skew-symmetric" else np.zeros(len(idx), dtype=bool)
        if np.any(wrong):
            line = entries[int(np.flatnonzero(wrong)[0])]
            where = "on or above" if symmetry == "skew-symmetric" else "above"
            raise bad(f"the header says {symmetry!r}, which lists one triangle only, but line {line[0]} "
                      f"({line[1].strip()!r}) is {where} the diagonal ({int(wrong.sum())} such entries)")


def _read(path: Path, name: str):
    if not path.exists():
        raise FileNotFoundError(f"Matrix Market file for {name} not found: {path}")
    _validate_mtx(path, name)
    try:
        return scipy.io.mmread(str(path))
    except (ValueError, OSError) as exc:
        raise ControlArgument(f"{path} is not a readable Matrix Market file ({name}): {exc}") from None


def load_mtx(prefix: str | os.PathLike, **kwargs) -> DescriptorSystem:
    """Read ``prefix + 'M.mtx'``, ... ``'C.mtx'`` into a :class:`DescriptorSystem`.

    Every file is checked completely before SciPy's reader sees it (a truncated file is refused,
    not read in part).

    Parameters
    ----------
    prefix : str or path
        Path prefix of the five files (as given to :func:`save_mtx`).
    **kwargs
        Options of the :class:`DescriptorSystem` constructor (``backend``, ``search_shifts``, ...).

    Returns
    -------
    DescriptorSystem
        The system, with a zero ``D``.

    Raises
    ------
    FileNotFoundError
        If one of the five files is missing.
    ControlArgument
        If a file is not a valid Matrix Market file, or the matrices fail the constructor's
        checks (complex or non-finite entries, ``M`` not SPD, ``G`` rank deficient).
    ControlDimension
        If the shapes of the matrices do not fit together.

    Examples
    --------
    >>> import tempfile
    >>> from descriptorlqr.synthetic import random_index2
    >>> prefix = tempfile.mkdtemp() + "/sys_"
    >>> _ = save_mtx(random_index2(20, 4), prefix)
    >>> load_mtx(prefix)
    DescriptorSystem(n_v=20, n_p=4, ninputs=2, noutputs=3, backend='superlu')
    """
    mats = {name: _read(_path(prefix, name), name) for name in _NAMES}
    for name in ("B", "C"):
        if sp.issparse(mats[name]):
            mats[name] = mats[name].toarray()
    return DescriptorSystem(*(mats[n] for n in _NAMES), **kwargs)


def save_feedback(K: np.ndarray, path: str | os.PathLike) -> Path:
    """Write a feedback ``K`` (``n_r x n_v``) as a dense Matrix Market file.

    Parameters
    ----------
    K : ndarray, (n_r, n_v)
        The feedback.
    path : str or path
        The file (folders are created).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    OSError
        If the folder cannot be created or the file cannot be written.
    ValueError, TypeError
        If ``K`` cannot be converted to a real array (numpy's errors).

    Examples
    --------
    >>> import tempfile
    >>> save_feedback(np.ones((2, 5)), tempfile.mkdtemp() + "/K.mtx").name
    'K.mtx'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    scipy.io.mmwrite(str(path), np.asarray(K, dtype=float), precision=17)
    return path


def load_feedback(path: str | os.PathLike) -> np.ndarray:
    """Read a feedback ``K`` written by :func:`save_feedback` (or NAVIER / M-M.E.S.S.).

    Parameters
    ----------
    path : str or path
        A Matrix Market file (dense or sparse).

    Returns
    -------
    ndarray
        The feedback as a real dense array.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ControlArgument
        If it is not a valid Matrix Market file, or holds a complex matrix.

    Examples
    --------
    >>> import tempfile
    >>> path = save_feedback(np.arange(6.0).reshape(2, 3), tempfile.mkdtemp() + "/K.mtx")
    >>> load_feedback(path)
    array([[0., 1., 2.],
           [3., 4., 5.]])
    """
    path = Path(path)
    mat = _read(path, "K")
    K = mat.toarray() if sp.issparse(mat) else np.asarray(mat)
    if np.iscomplexobj(K):
        raise ControlArgument(f"{path} holds a complex matrix: a feedback K is real")
    return K.astype(float)


def save_npz(sys: DescriptorSystem, path: str | os.PathLike, **extra) -> Path:
    """Store ``M, A, G, B, C, D`` and the search shifts (and extra arrays) in one ``.npz``; returns the path written.

    ``numpy.savez_compressed`` appends ``.npz`` to a name without it; the returned path has it.

    Parameters
    ----------
    sys : DescriptorSystem or control.StateSpace
        The system.
    path : str or path
        The file (folders are created).
    **extra
        Further arrays stored under their names.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ControlArgument
        If ``sys`` is a closed loop of :meth:`~descriptorlqr.system.DescriptorSystem.feedback`.
    OSError
        If the folder cannot be created or the file cannot be written.

    Examples
    --------
    >>> import tempfile
    >>> from descriptorlqr.synthetic import random_ode
    >>> save_npz(random_ode(5), tempfile.mkdtemp() + "/ode").suffix
    '.npz'
    """
    sys = as_system(sys)
    _open_loop_only(sys, "save_npz")
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {}
    for name in ("M", "A", "G"):
        m = sp.csr_matrix(getattr(sys, name))
        data.update({f"{name}_data": m.data, f"{name}_indices": m.indices, f"{name}_indptr": m.indptr,
                     f"{name}_shape": np.array(m.shape)})
    data.update(B=sys.B, C=sys.C, D=sys.D, search_shifts=np.asarray(sys.search_shifts, dtype=complex), **extra)
    np.savez_compressed(path, **data)
    return path


def load_npz(path: str | os.PathLike, **kwargs) -> DescriptorSystem:
    """Read a system written by :func:`save_npz`.

    Parameters
    ----------
    path : str or path
        The ``.npz`` file.
    **kwargs
        Options of the :class:`DescriptorSystem` constructor (``backend``, ``search_shifts``, ...).

    Returns
    -------
    DescriptorSystem
        The system with its ``D`` (zero for files written before systems carried one) and its
        ``search_shifts`` (unless given here).

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ControlArgument
        If the file is truncated, corrupt or not written by :func:`save_npz`, or the matrices
        fail the constructor's checks.
    ControlDimension
        If the shapes of the matrices do not fit together.

    Examples
    --------
    >>> import tempfile
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(5, seed=0)
    >>> back = load_npz(save_npz(sys, tempfile.mkdtemp() + "/ode"))
    >>> bool((back.A != sys.A).nnz == 0 and np.array_equal(back.B, sys.B))
    True
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"npz file not found: {path}")
    keys = [f"{n}_{part}" for n in ("M", "A", "G") for part in ("data", "indices", "indptr", "shape")] + ["B", "C"]
    arrays = read_npz_arrays(path, str(path))
    missing = [k for k in keys if k not in arrays]
    if missing:
        raise ControlArgument(f"{path} lacks the arrays {missing}: not a file written by save_npz")
    D = arrays.get("D")  # files written before systems carried D have none
    if "search_shifts" in arrays:  # where a flow model's instabilities are: its K0 search needs them
        kwargs.setdefault("search_shifts", tuple(arrays["search_shifts"]))
    mats = []
    for n in ("M", "A", "G"):
        try:
            mats.append(sp.csr_matrix((arrays[f"{n}_data"], arrays[f"{n}_indices"], arrays[f"{n}_indptr"]),
                                      shape=tuple(int(d) for d in arrays[f"{n}_shape"])))
        except (TypeError, ValueError) as exc:
            raise ControlArgument(f"{path}: the arrays of {n} do not form a sparse matrix: {exc}") from None
    return DescriptorSystem(*mats, arrays["B"], arrays["C"], D=D, **kwargs)


def _plain(value):
    """JSON form of the numpy scalars and arrays in a history (floats stay exact: JSON keeps 17 digits)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot store {type(value).__name__} in a result file")


def save_result(res: LQRResult, path: str | os.PathLike, **metadata) -> Path:
    """Store an LQR result in one ``.npz``: ``K``, the factor when kept, ``E``, the history, and what it is.

    ``metadata`` (JSON-able: say ``level``, ``Re`` of a flow model) is stored beside the method, the
    weights, the tolerance met, the certified residual and the package version; the command line's
    ``simulate --K`` compares ``level`` and ``Re`` with its own.

    Parameters
    ----------
    res : LQRResult
        The result of :func:`~descriptorlqr.lqr` (or :func:`~descriptorlqr.lqe`).
    path : str or path
        The file; it must end in ``.npz`` (folders are created).
    **metadata
        JSON-able values stored with the result (numpy scalars and arrays are converted).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ControlArgument
        If ``path`` does not end in ``.npz``.
    TypeError
        If a metadata value cannot be stored as JSON.
    OSError
        If the folder cannot be created or the file cannot be written.

    Examples
    --------
    >>> import tempfile
    >>> from descriptorlqr.synthetic import random_ode
    >>> res = random_ode(10, unstable=[0.3], seed=0).lqr(lam=2.0)
    >>> back = load_result(save_result(res, tempfile.mkdtemp() + "/K.npz", note="example"))
    >>> bool((back.K == res.K).all()), back.metadata["weights"]["lam"], back.metadata["note"]
    (True, 2.0, 'example')
    """
    path = Path(path)
    if path.suffix != ".npz":
        raise ControlArgument(f"path must end in .npz, got {path}")
    owned = sorted(set(metadata) & set(RESULT_OWN_KEYS))
    if owned:
        raise ControlArgument(f"metadata {owned} are the result's own fields (written from its history): "
                              f"choose other names")
    h = res.history
    fields = {f.name: getattr(h, f.name) for f in dataclasses.fields(h) if f.name not in _HISTORY_ARRAYS}
    about = {"format": RESULT_FORMAT, "version": __version__, "method": h.method, "converged": h.converged,
             "certified_residual": h.certified_residual, "weights": h.weights, **metadata}
    arrays = {"K": res.K, "E": np.asarray(res.E), "metadata": np.array(json.dumps(about, default=_plain)),
              "history": np.array(json.dumps(fields, default=_plain))}
    arrays.update({f"history_{name}": np.asarray(getattr(h, name)) for name in _HISTORY_ARRAYS})
    if res.S is not None:
        arrays["Z"] = res.S.Z
    return write_atomically(path, arrays, compressed=True)  # a run killed meanwhile leaves the old file whole


#: The fields of a result file's metadata that :func:`save_result` writes from the result itself.
RESULT_OWN_KEYS = ("format", "version", "method", "converged", "certified_residual", "weights")
#: The JSON types of the history's fields, by their annotation.
_FIELD_TYPES = {"str": str, "list": list, "float": (int, float), "dict": dict, "bool": bool}


def _vector(path: Path, name: str, data: dict) -> np.ndarray:
    if name not in data:
        raise ControlArgument(f"{path} is not a whole result file: it has no {name!r}")
    v = data[name]
    if v.ndim != 1 or v.dtype.kind not in "fc" or not np.all(np.isfinite(v)):
        raise ControlArgument(f"{path}: {name!r} must be a finite vector of numbers, got {v.dtype} of shape {v.shape}")
    return v


def _result_arrays(path: Path, data: dict):
    """``K``, ``E`` and the factor ``Z`` (or ``None``) of a result file, checked for type, shape and finiteness."""
    K = data.get("K")
    if K is None or K.ndim != 2 or K.dtype.kind != "f" or not np.all(np.isfinite(K)):
        what = "missing" if K is None else f"{K.dtype} of shape {K.shape}" + (
            " with non-finite entries" if K.dtype.kind == "f" and not np.all(np.isfinite(K)) else "")
        raise ControlArgument(f"{path}: K must be a finite real matrix, got {what}")
    E = _vector(path, "E", data)
    Z = data.get("Z")
    # a feedback K is n_r × n_v, a filter gain L (lqe) n_v × n_y: the factor has n_v rows
    if Z is not None and (Z.ndim != 2 or Z.dtype.kind != "f" or Z.shape[0] not in K.shape
                          or not np.all(np.isfinite(Z))):
        raise ControlArgument(f"{path}: the factor Z must be a finite real matrix of n_v rows, K's columns "
                              f"({K.shape[1]}, a feedback) or rows ({K.shape[0]}, a filter gain), got {Z.dtype} of "
                              f"shape {Z.shape}")
    return K, E, Z


def _history_fields(path: Path, fields) -> dict:
    """The history's JSON fields, each of its declared type (``steps`` a list of dicts)."""
    declared = {f.name: f for f in dataclasses.fields(LQRHistory)}
    if not isinstance(fields, dict) or set(fields) - set(declared):
        unknown = sorted(set(fields) - set(declared)) if isinstance(fields, dict) else type(fields).__name__
        raise ControlArgument(f"{path}: the history holds {unknown}, which an LQRHistory does not")
    for name, value in fields.items():
        kind = _FIELD_TYPES.get(declared[name].type)
        wrong = kind is not None and (not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool))
        if wrong or (name == "steps" and not all(isinstance(step, dict) for step in value)):
            raise ControlArgument(f"{path}: the history's {name!r} must be {declared[name].type}"
                                  f"{' of dicts' if name == 'steps' else ''}, got {value!r:.60}")
    return fields


def load_result(path: str | os.PathLike, system: DescriptorSystem | None = None) -> LQRResult:
    """Read a result written by :func:`save_result`; the metadata are in ``.metadata``.

    Parameters
    ----------
    path : str or path
        The ``.npz`` file.
    system : DescriptorSystem, optional
        The system the result must belong to: the file's fingerprint of the system it was
        computed for (``history.fingerprints['system']``) must be this one's.

    Returns
    -------
    LQRResult
        ``(K, S, E)`` with its ``.history``, and ``.metadata`` (method, weights, tolerance met,
        certified residual, package version and the caller's metadata).  ``S`` is ``None`` when
        the factor was not kept.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ControlArgument
        If the file is truncated or corrupt, not written by :func:`save_result`, or of another
        result format; with ``system``, if the file was computed for another system or records
        no fingerprint (an older file).

    Examples
    --------
    >>> import tempfile
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(10, unstable=[0.3], seed=0)
    >>> back = load_result(save_result(sys.lqr(lam=2.0), tempfile.mkdtemp() + "/K.npz"), system=sys)
    >>> back.history.method, back.S.Z.shape
    ('dense', (10, 10))
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"result file not found: {path}")
    data = read_npz_arrays(path, str(path))
    try:
        about = json.loads(str(data["metadata"]))
        fields = json.loads(str(data["history"]))
    except (KeyError, ValueError):
        raise ControlArgument(f"{path} is not a result file written by save_result") from None
    if about.get("format") != RESULT_FORMAT:
        raise ControlArgument(f"{path} holds {about.get('format')!r}, not {RESULT_FORMAT!r}")
    K, E, Z = _result_arrays(path, data)
    history = LQRHistory(**_history_fields(path, fields),
                         **{name: _vector(path, f"history_{name}", data) for name in _HISTORY_ARRAYS})
    if system is not None:
        _check_fingerprint(path, history, system)
    res = LQRResult(K, None if Z is None else LowRankFactor(Z), E, history)
    res.metadata = about
    return res


def _check_fingerprint(path: Path, history: LQRHistory, system) -> None:
    """Refuse a result file computed for another system than ``system``."""
    saved = history.fingerprints.get("system") if isinstance(history.fingerprints, dict) else None
    if saved is None:
        raise ControlArgument(f"{path} records no fingerprint of the system it was computed for (an older file): it "
                              "cannot be checked against this system; solve again, or load it without system=")
    if saved != as_system(system).fingerprint():
        raise ControlArgument(f"{path} was computed for another system: its fingerprint of the system's matrices "
                              f"({saved[:12]}…) is not this system's; K belongs to the system it was solved for")
