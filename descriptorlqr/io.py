"""Matrix Market and ``.npz`` storage of descriptor systems and feedbacks.

The Matrix Market layout is that of the paper's NAVIER matrices and M-M.E.S.S.:
``prefix + 'M.mtx'``, ``'A.mtx'``, ``'G.mtx'``, ``'B.mtx'``, ``'C.mtx'`` (and ``'K.mtx'``
for a feedback).  ``B`` may be stored dense (``n_v x n_r``) or sparse, ``C`` as ``n_a x n_v``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import scipy.io
import scipy.sparse as sp

from .errors import ControlArgument
from .system import DescriptorSystem

__all__ = ["save_mtx", "load_mtx", "save_npz", "load_npz", "save_feedback", "load_feedback"]

_NAMES = ("M", "A", "G", "B", "C")


def _path(prefix, name) -> Path:
    return Path(os.fspath(prefix) + f"{name}.mtx")


def save_mtx(sys: DescriptorSystem, prefix: str | os.PathLike) -> list[Path]:
    """Write ``M, A, G`` (sparse) and ``B, C`` (dense) as Matrix Market files ``prefix + 'X.mtx'``."""
    paths = []
    for name in _NAMES:
        path = _path(prefix, name)
        path.parent.mkdir(parents=True, exist_ok=True)
        mat = getattr(sys, name)
        scipy.io.mmwrite(str(path), mat if sp.issparse(mat) else np.asarray(mat), precision=17)
        paths.append(path)
    return paths


def _read(path: Path, name: str):
    if not path.exists():
        raise FileNotFoundError(f"Matrix Market file for {name} not found: {path}")
    try:
        return scipy.io.mmread(str(path))
    except (ValueError, OSError) as exc:
        raise ControlArgument(f"{path} is not a readable Matrix Market file ({name}): {exc}") from None


def load_mtx(prefix: str | os.PathLike, **kwargs) -> DescriptorSystem:
    """Read ``prefix + 'M.mtx'``, ... ``'C.mtx'`` into a :class:`DescriptorSystem`.

    Keyword arguments go to the :class:`DescriptorSystem` constructor.
    """
    mats = {name: _read(_path(prefix, name), name) for name in _NAMES}
    for name in ("B", "C"):
        if sp.issparse(mats[name]):
            mats[name] = mats[name].toarray()
    return DescriptorSystem(*(mats[n] for n in _NAMES), **kwargs)


def save_feedback(K: np.ndarray, path: str | os.PathLike) -> Path:
    """Write a feedback ``K`` (``n_r x n_v``) as a dense Matrix Market file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    scipy.io.mmwrite(str(path), np.asarray(K, dtype=float), precision=17)
    return path


def load_feedback(path: str | os.PathLike) -> np.ndarray:
    """Read a feedback ``K`` written by :func:`save_feedback` (or NAVIER / M-M.E.S.S.)."""
    mat = _read(Path(path), "K")
    return mat.toarray() if sp.issparse(mat) else np.asarray(mat)


def save_npz(sys: DescriptorSystem, path: str | os.PathLike, **extra) -> Path:
    """Store the five matrices (and extra arrays) in one compressed ``.npz``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {}
    for name in ("M", "A", "G"):
        m = sp.csr_matrix(getattr(sys, name))
        data.update({f"{name}_data": m.data, f"{name}_indices": m.indices, f"{name}_indptr": m.indptr,
                     f"{name}_shape": np.array(m.shape)})
    data.update(B=sys.B, C=sys.C, **extra)
    np.savez_compressed(path, **data)
    return path


def load_npz(path: str | os.PathLike, **kwargs) -> DescriptorSystem:
    """Read a system written by :func:`save_npz`."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"npz file not found: {path}")
    with np.load(path) as f:
        missing = [k for k in ("M_data", "A_data", "G_data", "B", "C") if k not in f]
        if missing:
            raise ControlArgument(f"{path} lacks the arrays {missing}")
        mats = [sp.csr_matrix((f[f"{n}_data"], f[f"{n}_indices"], f[f"{n}_indptr"]), shape=tuple(f[f"{n}_shape"]))
                for n in ("M", "A", "G")]
        return DescriptorSystem(*mats, f["B"], f["C"], **kwargs)
