"""Checkpoint files of long runs (Riccati iterations, simulations): written atomically, read with checks.

A checkpoint is an ``.npz`` file of named arrays.  :func:`save_checkpoint` writes it to a
temporary file and renames it, so a run killed while writing never leaves a half-written one;
:func:`read_checkpoint` reads one back as a plain dict, and a file that is not a readable
``.npz`` raises :class:`~descriptorlqr.errors.ControlArgument` naming the file.  What a checkpoint
must hold to be resumed is checked by the run that reads it.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from .errors import ControlArgument

__all__ = ["save_checkpoint", "read_checkpoint", "read_npz_arrays", "write_atomically"]


def save_checkpoint(path, **arrays) -> Path:
    """Write ``arrays`` to the ``.npz`` file ``path`` atomically.

    Parameters
    ----------
    path : str or Path
        The checkpoint file (its folder is made if missing).
    **arrays
        The named arrays (anything ``numpy.savez`` takes; no object arrays).

    Returns
    -------
    Path
        ``path``.

    Example
    -------
    >>> import tempfile, pathlib
    >>> path = save_checkpoint(pathlib.Path(tempfile.mkdtemp()) / "ck.npz", step=3)
    >>> int(read_checkpoint(path)["step"])
    3
    """
    return write_atomically(path, arrays)


def write_atomically(path, arrays: dict, *, compressed: bool = False) -> Path:
    """Write ``arrays`` to the ``.npz`` file ``path`` through a temporary file beside it, then rename.

    A run killed while writing leaves the previous file whole (the rename is atomic).

    Parameters
    ----------
    path : str or Path
        The file (its folder is made if missing).
    arrays : dict
        The named arrays.
    compressed : bool
        ``numpy.savez_compressed`` instead of ``numpy.savez``.

    Returns
    -------
    Path
        ``path``.

    Example
    -------
    >>> import tempfile, pathlib
    >>> write_atomically(pathlib.Path(tempfile.mkdtemp()) / "a.npz", {"x": np.ones(2)}, compressed=True).name
    'a.npz'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    (np.savez_compressed if compressed else np.savez)(tmp, **arrays)
    tmp.replace(path)
    return path


def read_checkpoint(path) -> dict:
    """The arrays of the checkpoint ``path`` as a dict (no pickled objects are loaded).

    Parameters
    ----------
    path : str or Path
        An existing checkpoint file.

    Returns
    -------
    dict
        ``{name: ndarray}``.

    Raises
    ------
    ControlArgument
        If the file is not a readable ``.npz`` archive of plain arrays.

    Example
    -------
    >>> import tempfile, pathlib
    >>> bad = pathlib.Path(tempfile.mkdtemp()) / "ck.npz"
    >>> _ = bad.write_text("not a checkpoint")
    >>> read_checkpoint(bad)
    Traceback (most recent call last):
    ...
    descriptorlqr.errors.ControlArgument: checkpoint ... is not a readable .npz file ...
    """
    return read_npz_arrays(path, f"checkpoint {path}", "; delete it to start afresh")


def read_npz_arrays(path, what: str, advice: str = "") -> dict:
    """The arrays of the ``.npz`` archive ``path`` (no pickled objects), or an error naming ``what``.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        How the error names the file (``"checkpoint out/ck.npz"``).
    advice : str
        Appended to the error.

    Returns
    -------
    dict
        ``{name: ndarray}``.

    Raises
    ------
    ControlArgument
        If the file is not a readable ``.npz`` archive: truncated, corrupt, a single ``.npy``
        array, or one holding pickled objects.

    Example
    -------
    >>> import tempfile, pathlib
    >>> one = pathlib.Path(tempfile.mkdtemp()) / "x.npy"
    >>> np.save(one, np.ones(3))
    >>> read_npz_arrays(one, "system file x.npy")
    Traceback (most recent call last):
    ...
    descriptorlqr.errors.ControlArgument: system file x.npy holds a single array (a .npy file), not an .npz archive
    """
    try:
        with open(path, "rb") as handle:
            loaded = np.load(handle, allow_pickle=False)
            if not isinstance(loaded, np.lib.npyio.NpzFile):
                raise ControlArgument(f"{what} holds a single array (a .npy file), not an .npz archive{advice}")
            with loaded as f:
                return {k: f[k] for k in f.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ControlArgument(f"{what} is not a readable .npz file (truncated or corrupt?): "
                              f"{type(exc).__name__}: {exc}{advice}") from None
