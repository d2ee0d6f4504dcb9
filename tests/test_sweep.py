"""Sweeps (``descriptorlqr.sweep``): serial and Dask rows agree, the file holds every row once with
its history, a resumed sweep runs only what is missing, a killed worker loses and duplicates nothing."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys

import numpy as np
import pytest

from descriptorlqr.cli import main
from descriptorlqr.sweep import SweepGrid, SweepTask, history_from_row, local_cluster, run_sweep
from descriptorlqr.sweep.dask_runner import ONE_THREAD
from descriptorlqr.sweep.store import _load

#: Stable level-0 flows (Re below the critical one: K0 = 0), a few seconds a row.
GRID = SweepGrid(levels=[0], re=[60, 100])


def _strict(text: str) -> dict:
    """The JSON, refusing NaN and Infinity (which the standard does not have)."""
    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")
    return json.loads(text, parse_constant=refuse)


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


@contextlib.contextmanager
def _one_blas_thread():
    """One BLAS thread here and in the processes started from here, as the Dask workers have.

    For the tests' time only: on the 2 shared cores of the test machine, busy with other jobs, two
    OpenBLAS threads made a level-0 row take 12-25 s instead of 2-4 s.
    """
    from threadpoolctl import threadpool_limits

    with pytest.MonkeyPatch.context() as mp, threadpool_limits(limits=1):
        for name, value in ONE_THREAD.items():  # also the budget of descriptorlqr.linalg.threads' dense phases
            mp.setenv(name, value)
        yield


@pytest.fixture()
def one_blas_thread():
    with _one_blas_thread():
        yield


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The grid solved one row after another in this process, with its K files."""
    with _one_blas_thread():
        return run_sweep(GRID, tmp_path_factory.mktemp("sweep") / "serial.json", save_K=True, progress=False)


def test_the_file_holds_every_row_once_with_its_history(serial):
    text = serial.path.read_text()
    data = _strict(text)
    keys = [t.key for t in GRID.tasks()]
    assert list(data["rows"]) == keys == list(serial.rows) == serial.ran and serial.kept == []
    for key, row in data["rows"].items():
        assert text.count(json.dumps(key) + ": {") == 1 and row["key"] == key  # one row under the key
        assert row["status"] == "ok" and row["error"] is None and row["converged"], row["error"]
        h = row["history"]
        assert h["method"] == "radi" and h["K0_source"] == "zero" and h["certified_residual"] < 1e-10
        assert h["residuals"] == [s["residual"] for s in h["steps"]] and len(h["steps"][0]["radi_residuals"]) > 5
        assert set(h["shifts"]) == {"real", "imag"} and h["timings"]["certificate"] > 0
        assert h["steps"][0]["kchange"] is None  # a RADI step has no K change: NaN in the history, null here
        restored = history_from_row(row)
        assert restored.residuals == h["residuals"] and np.iscomplexobj(restored.shifts)
        assert "certified residual" in restored.table()
        assert row["worker"] == {"address": None, "host": row["worker"]["host"], "pid": os.getpid()}
        assert row["attempt"] == 1 and row["run"] == 0 and row["peak_rss_bytes"] > 50 * 2**20
        K = np.load(serial.path.parent / row["K_file"])
        assert K.shape == tuple(row["K_shape"]) and _rel(np.linalg.norm(K), row["K_norm"]) < 1e-12
    run = data["runs"][0]
    assert run["mode"] == "serial" and run["seconds"] > 0 and run["ran"] == 2 and run["cores"] == os.cpu_count()
    assert run["grid"]["re"] == [60, 100] and run["version"] and run["command"]


def test_two_workers_give_the_serial_rows_with_one_blas_thread_each(serial, tmp_path, monkeypatch):
    for name in ONE_THREAD:  # the workers get their one thread from the sweep, not from this process
        monkeypatch.delenv(name, raising=False)
    environ = {k: os.environ.get(k) for k in ONE_THREAD}
    result = run_sweep(GRID, tmp_path / "workers.json", workers=2, progress=False)
    assert {k: os.environ.get(k) for k in ONE_THREAD} == environ  # the nanny's settings do not stay here
    assert list(result.rows) == list(serial.rows)
    for key, row in result.rows.items():
        assert row["status"] == "ok" and _rel(row["K_norm"], serial.rows[key]["K_norm"]) <= 1e-9
        assert row["worker"]["address"].startswith("tcp://127.0.0.1:") and row["worker"]["pid"] != os.getpid()
        assert set(row["threads"].values()) == {1}, row["threads"]  # every BLAS/OpenMP library the solve loaded
    workers = _strict(result.path.read_text())["runs"][0]["workers"]
    assert len(workers) == 2
    for info in workers.values():
        assert info["environ"] == ONE_THREAD and info["threads"]["openblas"] == 1


def test_a_resumed_sweep_runs_only_the_row_removed_from_its_file(serial, tmp_path, one_blas_thread):
    path = shutil.copy(serial.path, tmp_path / "resume.json")
    data = json.loads(path.read_text())
    removed = list(data["rows"])[1]
    del data["rows"][removed]
    path.write_text(json.dumps(data))
    result = run_sweep(GRID, path, progress=False)
    assert result.ran == [removed] and result.kept == [k for k in serial.rows if k != removed]
    after = _strict(path.read_text())
    assert list(after["rows"]) == list(serial.rows) and len(after["runs"]) == 2
    assert after["rows"][removed]["run"] == 1 and after["runs"][1]["kept"] == 1
    for key in result.kept:  # untouched
        assert after["rows"][key] == data["rows"][key]
    assert main(["sweep", "--levels", "0", "--re", "60", "100", "--out", str(path)]) == 0  # all kept: runs nothing
    assert len(_strict(path.read_text())["runs"]) == 3


def test_a_file_of_another_sweep_is_refused_and_a_larger_grid_resumes_it(serial, tmp_path):
    with pytest.raises(ValueError, match="differ from this sweep's in tol"):
        run_sweep(SweepGrid(levels=[0], re=[60, 100], tol=1e-8), serial.path, progress=False)
    with pytest.raises(ValueError, match="differ from this sweep's in method"):
        run_sweep(SweepGrid(levels=[0], re=[60, 100], methods=["newton-adi"]), serial.path, progress=False)
    larger = SweepGrid(levels=[0], re=[60, 80, 100]).tasks()
    assert list(_load(serial.path, larger)["rows"]) == list(serial.rows)
    (tmp_path / "other.json").write_text('{"rows": []}')
    with pytest.raises(ValueError, match="is not a sweep file"):
        run_sweep(GRID, tmp_path / "other.json", progress=False)


@pytest.mark.parametrize(("edit", "message"), [
    (lambda row: row.pop("history"), "is marked 'ok' but has no 'history'"),
    (lambda row: row.update(history=None), "has 'history' of type NoneType"),
    (lambda row: row.update(K_norm="big"), "has 'K_norm' of type str"),
    (lambda row: row["history"].update(certified_residual="1e-12"), "has no certified residual in its history"),
])
def test_a_kept_row_that_lost_what_it_shows_is_refused_by_name(serial, tmp_path, edit, message):
    """A row without its history used to be kept and fail in table() with a KeyError traceback."""
    data = json.loads(serial.path.read_text())
    key = list(data["rows"])[0]
    edit(data["rows"][key])
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=f"edited.json: row '{key}' {message}, so it cannot be kept"):
        run_sweep(GRID, path, progress=False)


def test_a_failing_solve_is_a_failed_row_and_runs_again_on_resume(tmp_path, one_blas_thread):
    task = SweepTask(level=0, Re=60, options={"shifts": "projection"})  # a Newton-ADI strategy: lqr refuses it
    result = run_sweep([task], tmp_path / "failing.json", progress=False)
    row = result.rows[task.key]
    assert result.failed == [task.key] and row["status"] == "failed" and row["history"] is None
    assert "ControlArgument" in row["error"] and "projection" in row["error"]
    assert "failed: " + task.key in result.table()
    again = run_sweep([task], tmp_path / "failing.json", progress=False)
    assert again.ran == [task.key] and again.rows[task.key]["run"] == 1


def test_an_isolated_row_has_its_own_process_and_peak_memory(serial, tmp_path, one_blas_thread):
    task = GRID.tasks()[0]
    result = run_sweep([task], tmp_path / "isolated.json", isolate=True, save_K=True, progress=False)
    row = result.rows[task.key]
    assert row["status"] == "ok" and row["peak_rss_scope"] == "fresh process" and row["worker"]["pid"] != os.getpid()
    assert _rel(row["K_norm"], serial.rows[task.key]["K_norm"]) <= 1e-9
    assert _rel(np.linalg.norm(np.load(result.path.parent / row["K_file"])), row["K_norm"]) < 1e-12


def test_a_worker_killed_mid_run_loses_and_duplicates_no_row(serial, tmp_path):
    """Once the first row is in, the other worker (busy with its row) is killed with SIGKILL: its rows
    run again (attempt 2) on the survivor or the restarted worker, and each row arrives once."""
    grid = SweepGrid(levels=[0], re=[60, 80, 100])
    keys = [t.key for t in grid.tasks()]
    delivered, killed = [], []
    with local_cluster(2) as cluster:
        from distributed import Client

        with Client(cluster) as client:
            pids = client.run(os.getpid)

        def kill_the_other_worker(row):
            delivered.append(row["key"])
            if not killed:
                victim = next(pid for address, pid in pids.items() if address != row["worker"]["address"])
                os.kill(victim, signal.SIGKILL)
                killed.append(victim)

        result = run_sweep(grid, tmp_path / "killed.json", scheduler=cluster.scheduler_address,
                           on_row=kill_the_other_worker, progress=False)
    rows = _strict(result.path.read_text())["rows"]
    assert killed and sorted(delivered) == sorted(keys) and len(delivered) == len(keys)  # none lost, none twice
    assert list(rows) == keys and all(r["status"] == "ok" for r in rows.values())
    assert killed[0] not in {r["worker"]["pid"] for r in rows.values()}  # the killed process delivered nothing
    assert max(r["attempt"] for r in rows.values()) >= 2  # the kill interrupted a row, which ran again
    for key in serial.rows:
        assert _rel(rows[key]["K_norm"], serial.rows[key]["K_norm"]) <= 1e-9


@pytest.mark.slow
def test_a_row_whose_workers_keep_dying_is_a_failed_row_that_a_resume_runs_again(serial, tmp_path):
    """With ``allowed-failures`` 0 one death is too many: Dask gives up on the row (KilledWorker), the
    sweep records it as failed, and the same sweep again runs just that row (13 s with both cores
    loaded by other jobs: slow, so that the default sweep tests stay near a minute even then)."""
    import dask
    from distributed import Client

    path, killed = tmp_path / "killed_worker.json", []
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), local_cluster(2) as cluster:
        with Client(cluster) as client:
            pids = client.run(os.getpid)

        def kill_the_other_worker(row):
            if not killed:
                killed.append(next(pid for address, pid in pids.items() if address != row["worker"]["address"]))
                os.kill(killed[0], signal.SIGKILL)

        first = run_sweep(GRID, path, scheduler=cluster.scheduler_address, on_row=kill_the_other_worker,
                          progress=False)
        assert list(first.rows) == list(serial.rows) and len(first.failed) == 1, first.table()
        (lost,) = first.failed
        assert first.rows[lost]["error"].startswith("KilledWorker: ") and first.rows[lost]["worker"] is None
        again = run_sweep(GRID, path, scheduler=cluster.scheduler_address, progress=False)
    assert again.ran == [lost] and again.failed == [] and again.rows[lost]["status"] == "ok"


def test_an_isolated_row_whose_process_dies_is_a_failed_row(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "executable", shutil.which("false"))  # a "Python" that exits with 1 at once
    task = GRID.tasks()[0]
    row = run_sweep([task], tmp_path / "died.json", isolate=True, progress=False).rows[task.key]
    assert row["status"] == "failed" and row["error"] == "the row's process ended with exit code 1"


@pytest.mark.parametrize(("make", "message"), [
    (lambda: SweepGrid(levels=[], re=[100]), "levels is empty"),
    (lambda: SweepGrid(levels=[0], re=100), "re must be a sequence"),
    (lambda: SweepTask(level=-1, Re=100), "level must be an integer >= 0, got -1"),
    (lambda: SweepTask(level=0, Re=0), "Re must be a positive finite number"),
    (lambda: SweepTask(level=0, Re=100, tol=2), r"tol must be a number in \(0, 1\)"),
    (lambda: SweepTask(level=0, Re=100, model="nope"), "model must be one of"),
    (lambda: SweepTask(level=0, Re=100, method="newton"), "method must be one of"),
    (lambda: SweepTask(level=0, Re=100, options={"checkpoint": "c.npz"}), "not sweep options"),
    (lambda: SweepTask(level=0, Re=100, options={"adi_tol": "exact"}), "not used by method 'radi'"),
    (lambda: SweepTask(level=0, Re=100, options={"shifts": [-1.0]}), "option shifts must be a string"),
    (lambda: run_sweep([], "x.json"), "tasks is empty"),
    (lambda: run_sweep(GRID, "x.json", workers=-1), "workers must be an integer >= 0"),
    (lambda: run_sweep(GRID, "x.json", workers=2, scheduler="tcp://127.0.0.1:1"), "not both"),
    (lambda: local_cluster(0).__enter__(), "workers must be an integer >= 1"),
])
def test_bad_input_is_refused_naming_the_argument(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_dask_is_imported_only_when_a_sweep_with_workers_starts():
    code = ("import json, sys, descriptorlqr, descriptorlqr.sweep, descriptorlqr.cli\n"
            "descriptorlqr.sweep.SweepGrid(levels=[0], re=[60]).tasks()\n"
            "print(json.dumps([m for m in ('dask', 'distributed') if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and json.loads(out.stdout) == [], out.stderr


def test_an_unreachable_scheduler_is_one_clear_error_and_writes_nothing(tmp_path, capsys):
    with pytest.raises(ValueError, match="cannot connect to 'tcp://127.0.0.1:9' within 1 s"):
        run_sweep(GRID, tmp_path / "s.json", scheduler="tcp://127.0.0.1:9", connect_timeout=1)
    assert not (tmp_path / "s.json").exists()
    assert main(["sweep", "--levels", "-1", "--re", "100", "--out", str(tmp_path / "s.json")]) == 2
    assert capsys.readouterr().err.strip() == "descriptorlqr sweep: error: level must be an integer >= 0, got -1"
