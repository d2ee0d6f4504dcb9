"""An LQR result file gives back exactly what was stored, and says what it was computed for."""

import json

import numpy as np
import pytest

import descriptorlqr as dl
from descriptorlqr.synthetic import random_index2


def _text(value) -> str:
    return json.dumps(value, default=lambda v: v.item() if isinstance(v, np.generic) else v.tolist(), sort_keys=True)


@pytest.mark.parametrize("factor", [True, False])
def test_a_result_file_loads_back_exactly(tmp_path, factor):
    sys = random_index2(60, 10, unstable=[0.3, 0.1 + 2j], seed=3)
    res = sys.lqr(Qy=np.diag([1.0, 2.0, 3.0]), method="radi", factor=factor)
    back = dl.load_result(dl.save_result(res, tmp_path / "r.npz", level=None, note="synthetic"))
    np.testing.assert_array_equal(back.K, res.K)
    np.testing.assert_array_equal(back.E, res.E)
    if factor:
        np.testing.assert_array_equal(back.S.Z, res.S.Z)
    else:
        assert back.S is None
    for name in ("steps", "certificate", "closed_loop", "timings", "weights", "solver", "shift_memory"):
        # as JSON text: equal floats print equal, and NaN (RADI's K change) equals NaN
        assert _text(getattr(back.history, name)) == _text(getattr(res.history, name)), name
    np.testing.assert_array_equal(back.history.shifts, res.history.shifts)
    np.testing.assert_array_equal(back.history.open_loop_unstable, res.history.open_loop_unstable)
    assert back.history.certified_residual == res.history.certified_residual
    assert back.metadata["weights"] == {"Q": "output", "lam": 1.0, "R": "identity"}
    assert back.metadata["note"] == "synthetic" and back.metadata["version"] == dl.__version__


def test_other_files_are_refused_by_name(tmp_path):
    np.savez(tmp_path / "other.npz", K=np.zeros((2, 3)))
    with pytest.raises(dl.ControlArgument, match="not a result file"):
        dl.load_result(tmp_path / "other.npz")
    with pytest.raises(dl.ControlArgument, match="must end in .npz"):
        dl.save_result(random_index2(30, 5, seed=0).lqr(), tmp_path / "K.mtx")


def _edited(path, tmp_path, **changes):
    """A copy of the result file ``path`` with some arrays replaced (``None`` drops one)."""
    with np.load(path) as f:
        data = {k: f[k] for k in f.files}
    for name, value in changes.items():
        if value is None:
            data.pop(name)
        else:
            data[name] = value
    out = tmp_path / "edited.npz"
    np.savez(out, **data)
    return out


def test_a_result_file_is_checked_before_it_is_believed(tmp_path):
    res = random_index2(30, 5, seed=0).lqr(method="radi")
    path = dl.save_result(res, tmp_path / "r.npz")
    owned = r"metadata \['converged', 'method'\] are the result's own fields"
    with pytest.raises(dl.ControlArgument, match=owned):
        dl.save_result(res, tmp_path / "r.npz", converged=True, method="mine")
    K = res.K.copy()
    K[0, 0] = np.nan
    with pytest.raises(dl.ControlArgument, match="K must be a finite real matrix, got float64 .* non-finite"):
        dl.load_result(_edited(path, tmp_path, K=K))
    wrong_rows = r"the factor Z must be a finite real matrix of n_v rows, K's columns \(20, a feedback\) or rows"
    with pytest.raises(dl.ControlArgument, match=wrong_rows):
        dl.load_result(_edited(path, tmp_path, K=res.K[:, :20]))
    history = json.loads(str(np.load(path)["history"]))
    history["steps"] = "abc"
    with pytest.raises(dl.ControlArgument, match="the history's 'steps' must be list of dicts, got 'abc'"):
        dl.load_result(_edited(path, tmp_path, history=np.array(json.dumps(history))))
    with pytest.raises(dl.ControlArgument, match="it has no 'E'"):
        dl.load_result(_edited(path, tmp_path, E=None))
    assert np.array_equal(dl.load_result(path).K, res.K)  # the file written is whole


def test_save_result_replaces_a_file_atomically(tmp_path, monkeypatch):
    res = random_index2(30, 5, seed=0).lqr()
    path = dl.save_result(res, tmp_path / "K.npz")
    before = path.read_bytes()

    def killed(*args, **kwargs):
        raise KeyboardInterrupt  # the run stops while the new file is written

    monkeypatch.setattr(np, "savez_compressed", killed)
    with pytest.raises(KeyboardInterrupt):
        dl.save_result(res, path)
    assert path.read_bytes() == before


def test_a_result_file_knows_the_system_it_was_computed_for(tmp_path):
    """A K of system A loaded against system B of the same shape is refused by name (not silently applied)."""
    a, b = random_index2(30, 5, seed=0), random_index2(30, 5, seed=1)
    res = a.lqr(method="radi")
    path = dl.save_result(res, tmp_path / "K.npz")
    assert np.array_equal(dl.load_result(path, system=a).K, res.K)
    with pytest.raises(dl.ControlArgument, match=r"K.npz was computed for another system: its fingerprint"):
        dl.load_result(path, system=b)
    history = json.loads(str(np.load(path)["history"]))
    assert history["fingerprints"]["system"] == a.fingerprint()
    assert history["fingerprints"]["weights"] != a.lqr(method="radi", lam=2.0).history.fingerprints["weights"]
    del history["fingerprints"]
    older = _edited(path, tmp_path, history=np.array(json.dumps(history)))
    assert dl.load_result(older).history.fingerprints == {}  # an older file still loads on its own
    with pytest.raises(dl.ControlArgument, match="records no fingerprint of the system"):
        dl.load_result(older, system=a)
    L = a.lqe(rv=0.1)  # the filter's file names the plant, not the dual system it solved
    assert dl.load_result(dl.save_result(L, tmp_path / "L.npz"), system=a).history.method == L.history.method
