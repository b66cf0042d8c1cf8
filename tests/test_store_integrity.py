"""The results store is never corrupted: a damaged store (truncated, a row that does not parse, an empty file) is
refused with ``sf.StoreError`` naming its path and left untouched, by ``sf.load_results`` and by
``sweep --resume``; reading never writes and works on a read-only mount; two sweeps started together on one fresh
store do not mix their grids; a ``failed`` or ``lost`` result never replaces an ``ok`` one; a full disk stops a
sweep or ``bench --out`` with a clear message, keeping the finished runs and leaving no partial file."""

from __future__ import annotations

import contextlib
import copy
import os
import pickle
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.harness.cli import main
from safetyfilter.harness.store import STATUSES, ResultStore, run_key

ROOT = Path(__file__).resolve().parent.parent
GRID = ["--scenario", "paper-exp", "--duration", "0.05", "--jobs", "1", "--format", "csv"]


def sweep(*args: str) -> int:
    return main(["sweep", *args])


@pytest.fixture(scope="module")
def valid_store(tmp_path_factory) -> tuple[bytes, list[dict]]:
    """The bytes of a closed store of 3 runs, and its rows."""
    path = tmp_path_factory.mktemp("valid") / "s.sqlite"
    assert sweep(*GRID, "--param", "n=2,3,4", "--store", str(path)) == 0
    assert sorted(p.name for p in path.parent.iterdir()) == ["s.sqlite"]  # a single file once closed,
    assert path.read_bytes()[18:20] == b"\x01\x01"  # in rollback-journal mode (no log needed to read it)
    return path.read_bytes(), sf.load_results(path).to_dict("records")


def snapshot(directory: Path) -> dict:
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(directory.iterdir())}


def same_rows(got: list[dict], original: list[dict]) -> bool:
    by_key = {r["key"]: r for r in original}
    return all(r["key"] in by_key and _eq(r, by_key[r["key"]]) for r in got)


def _eq(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]) for k in a)


def read_or_refuse(path: Path, original: list[dict]) -> None:
    """load_results either refuses with StoreError naming ``path``, or returns only intact rows; it writes
    nothing in the directory."""
    before = snapshot(path.parent)
    try:
        rows = sf.load_results(path)
    except sf.StoreError as exc:
        assert str(path) in str(exc) and exc.path == str(path)
    else:
        assert same_rows(rows.to_dict("records"), original)
    assert snapshot(path.parent) == before  # reading never writes, leaves no -wal/-shm


# --- truncated and damaged stores ------------------------------------------------------------------------------

@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fraction=st.floats(0, 1, exclude_max=True))
def test_load_results_refuses_every_truncated_store_and_never_writes(tmp_path_factory, valid_store, fraction):
    data, _ = valid_store
    path = tmp_path_factory.mktemp("cut") / "s.sqlite"
    path.write_bytes(data[:int(fraction * len(data))])
    before = snapshot(path.parent)
    with pytest.raises(sf.StoreError) as info:  # never a raw TypeError, JSONDecodeError or sqlite3 error
        sf.load_results(path)
    assert str(info.value).startswith(f"results store {path}: ") and info.value.path == str(path)
    assert snapshot(path.parent) == before  # reading never writes: no table, no -wal/-shm/-journal


def _cut_points(size: int) -> list[int]:
    return [0, 10, 16, 50, 99, 100, 101, 1024, 4095, 4096, 4097, 8192, 10000, size - 4096, size - 100, size - 1]


def test_load_results_at_a_spread_of_cut_points(tmp_path, valid_store):
    data, original = valid_store
    for cut in _cut_points(len(data)):
        path = tmp_path / f"cut{cut}" / "s.sqlite"
        path.parent.mkdir()
        path.write_bytes(data[:cut])
        before = snapshot(path.parent)
        with pytest.raises(sf.StoreError) as info:
            sf.load_results(path)
        assert str(path) in str(info.value), (cut, info.value)
        assert snapshot(path.parent) == before, cut
    whole = tmp_path / "whole" / "s.sqlite"
    whole.parent.mkdir()
    whole.write_bytes(data)
    read_or_refuse(whole, original)
    assert len(sf.load_results(whole)) == len(original)


def test_an_empty_file_is_refused_and_stays_empty(tmp_path, capsys):
    path = tmp_path / "empty.sqlite"
    path.touch()
    with pytest.raises(sf.StoreError, match=r"empty\.sqlite: an empty file \(0 bytes\)"):
        sf.load_results(path)
    assert path.stat().st_size == 0
    assert sweep(*GRID, "--store", str(path), "--resume") == 2
    assert "an empty file (0 bytes)" in capsys.readouterr().err
    assert path.stat().st_size == 0 and sorted(p.name for p in tmp_path.iterdir()) == ["empty.sqlite"]


@pytest.mark.parametrize("cut", [4096, 10000, -4096, -1])
def test_resume_refuses_a_truncated_store_and_leaves_it_untouched(tmp_path, valid_store, capsys, cut):
    data, _ = valid_store
    path = tmp_path / "s.sqlite"
    path.write_bytes(data[:cut])
    before = snapshot(tmp_path)
    assert sweep(*GRID, "--param", "n=2,3,4,5", "--store", str(path), "--resume") == 2
    err = capsys.readouterr().err
    assert f"results store {path}: " in err and "Traceback" not in err
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize(("column", "value"), [("metrics", "{not json"), ("params", "[1, 2]"), ("status", "done"),
                                               ("metrics", None)])
def test_a_row_that_does_not_parse_is_refused_by_reading_and_resuming(tmp_path, valid_store, capsys, column, value):
    data, _ = valid_store
    path = tmp_path / "s.sqlite"
    path.write_bytes(data)
    with contextlib.closing(sqlite3.connect(path)) as db:  # a damaged row in a file SQLite reads fine
        if value is None:  # a NOT NULL column: only a rebuilt table can hold a NULL
            db.execute("PRAGMA writable_schema=ON")
            db.execute("UPDATE sqlite_master SET sql=replace(sql, 'metrics TEXT NOT NULL', 'metrics TEXT') "
                       "WHERE name='runs'")
            db.commit()
            db.close()
            db = sqlite3.connect(path)
        db.execute(f"UPDATE runs SET {column}=? WHERE rowid=2", (value,))
        db.commit()
    before = snapshot(tmp_path)
    with pytest.raises(sf.StoreError, match=r"the run in row 2 does not parse"):
        sf.load_results(path)
    assert sweep(*GRID, "--param", "n=2,3", "--store", str(path), "--resume") == 2
    assert "the run in row 2 does not parse" in capsys.readouterr().err
    assert snapshot(tmp_path) == before


def test_a_crashed_writers_log_cut_anywhere_gives_intact_rows_or_the_error(tmp_path, valid_store):
    """A store copied while its writer was running (the main file and its write-ahead log): the log cut at any
    point reads as the runs committed in what is left, or is refused; the files are not changed."""
    _, original = valid_store
    live = tmp_path / "live" / "s.sqlite"
    live.parent.mkdir()
    store = ResultStore(live)
    for r in original:
        ident = {"scenario": r["scenario"], "law": r["law"], "backend": r["backend"],
                 "params": {k: r[k] for k in r if "." in k}, "seed": r["seed"]}
        store.put(r["key"], ident, r["status"], r["error"], {"switches": r["switches"]}, r["wall_s"])
    main_bytes, wal = live.read_bytes(), Path(f"{live}-wal").read_bytes()
    store.close()
    expected = {r["key"] for r in original}
    for cut in sorted({0, 32, 100, len(wal) // 3, len(wal) // 2, len(wal) - 1, len(wal)}):
        path = tmp_path / f"wal{cut}" / "s.sqlite"
        path.parent.mkdir()
        path.write_bytes(main_bytes)
        Path(f"{path}-wal").write_bytes(wal[:cut])
        kept = (main_bytes, Path(f"{path}-wal").read_bytes())
        try:
            rows = sf.load_results(path)
        except sf.StoreError as exc:
            assert str(path) in str(exc)
        else:  # a prefix of the runs, in the order they were committed
            order = [r["key"] for r in original]
            keys = list(rows["key"]) if len(rows) else []
            assert keys == order[:len(keys)]
        assert (path.read_bytes(), Path(f"{path}-wal").read_bytes()) == kept
    assert set(sf.load_results(tmp_path / f"wal{len(wal)}" / "s.sqlite")["key"]) == expected


# --- a read-only mount --------------------------------------------------------------------------------------------

@contextlib.contextmanager
def tmpfs(path: Path, size: str):
    """A tmpfs of ``size`` at ``path`` (unmounted on exit), or the test is skipped where mounting is not allowed."""
    path.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True,
                          text=True)
    if done.returncode:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.strip()}): needs root with CAP_SYS_ADMIN")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def remount_ro(path: Path) -> None:
    subprocess.run(["mount", "-o", "remount,ro", str(path)], check=True)


def test_a_store_on_a_read_only_mount_reads(tmp_path, valid_store, capsys):
    data, original = valid_store
    with tmpfs(tmp_path / "ro", "1m") as mnt:
        (mnt / "closed.sqlite").write_bytes(data)
        (mnt / "legacy.sqlite").write_bytes(data)  # WAL mode recorded in the file, its log gone (older writers)
        with contextlib.closing(sqlite3.connect(mnt / "legacy.sqlite")) as db:
            assert db.execute("PRAGMA journal_mode=WAL").fetchone()[0] == "wal"
        assert sorted(p.name for p in mnt.iterdir()) == ["closed.sqlite", "legacy.sqlite"]
        remount_ro(mnt)
        before = snapshot(mnt)
        for name in ("closed.sqlite", "legacy.sqlite"):
            rows = sf.load_results(mnt / name).to_dict("records")
            assert len(rows) == len(original) and same_rows(rows, original)
            assert sweep("--store", str(mnt / name), "--export", str(tmp_path / f"{name}.csv")) == 0
            assert len((tmp_path / f"{name}.csv").read_text().splitlines()) == len(original) + 1
        assert snapshot(mnt) == before
        assert sweep(*GRID, "--store", str(mnt / "closed.sqlite"), "--resume") == 2  # writing: refused, said
        assert "closed.sqlite" in capsys.readouterr().err


# --- two sweeps at once -------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_two_sweeps_of_different_grids_on_one_fresh_store_do_not_mix(tmp_path):
    store = tmp_path / "s.sqlite"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "safetyfilter", "sweep", *GRID, "--store", str(store)]
    procs = [subprocess.Popen([*cmd, "--param", grid], cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True) for grid in ("n=2,3", "n=4,5,6")]
    results = [(p.wait(300), p.stderr.read()) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    loser = next(err for code, err in results if code)
    assert "already holds" in loser and "another grid" in loser and "pass --resume" in loser
    runs = sf.load_results(store)
    assert sorted(runs["law.n"]) in ([2, 3], [4, 5, 6])
    with contextlib.closing(sqlite3.connect(f"file:{store}?mode=ro", uri=True)) as db:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


# --- a failed or lost result never replaces an ok one -----------------------------------------------------------

@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(statuses=st.lists(st.sampled_from(STATUSES), min_size=1, max_size=6))
def test_failed_or_lost_never_overwrites_ok(tmp_path_factory, statuses):
    path = tmp_path_factory.mktemp("put") / "s.sqlite"
    key = run_key("paper-exp", "reduced", "analytic", {}, 0)
    ident = {"scenario": "paper-exp", "law": "reduced", "backend": "analytic", "params": {}, "seed": 0}
    with ResultStore(path) as store:
        for i, status in enumerate(statuses):
            written = store.put(key, ident, status, "" if status == "ok" else f"error {i}", {"switches": i})
            assert written == (status == "ok" or "ok" not in statuses[:i])
    (row,) = sf.load_results(path).to_dict("records")
    if "ok" in statuses:
        last_ok = max(i for i, s in enumerate(statuses) if s == "ok")
        assert (row["status"], row["switches"]) == ("ok", last_ok)
    else:
        assert (row["status"], row["error"]) == (statuses[-1], f"error {len(statuses) - 1}")


def test_a_store_refuses_pickling_and_copying_with_a_reason(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        for attempt in (pickle.dumps, copy.deepcopy, copy.copy):
            with pytest.raises(TypeError, match="open SQLite connection"):
                attempt(store)
    err = sf.StoreError(tmp_path / "s.sqlite", "damaged")
    again = pickle.loads(pickle.dumps(err))
    assert (str(again), again.path) == (str(err), err.path) and isinstance(again, ValueError)


def test_a_read_only_store_refuses_writes(tmp_path, valid_store):
    path = tmp_path / "s.sqlite"
    path.write_bytes(valid_store[0])
    with ResultStore(path, readonly=True) as store:
        with pytest.raises(sf.StoreError, match="opened read-only"):
            store.put("k", {"scenario": "a", "law": "b", "backend": "c", "params": {}, "seed": None}, "ok")
        with pytest.raises(sf.StoreError, match="opened read-only"):
            store.claim(["k"])
    assert path.read_bytes() == valid_store[0]


# --- a full disk ----------------------------------------------------------------------------------------------------

def fill(mnt: Path, leave: int, name: str = "filler") -> None:
    """Fill the file system at ``mnt`` to ``leave`` bytes free."""
    st_ = os.statvfs(mnt)
    free = st_.f_bavail * st_.f_frsize
    with (mnt / name).open("wb") as fh:
        try:
            fh.write(b"\0" * max(0, free - leave))
        except OSError:
            pass


def test_a_full_disk_stops_a_sweep_cleanly_keeping_the_finished_runs(tmp_path, capsys):
    with tmpfs(tmp_path / "full", "1m") as mnt:
        store = mnt / "s.sqlite"
        fill(mnt, 96 * 1024)
        grid = [*GRID, "--param", "n=2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21"]
        assert sweep(*grid, "--store", str(store)) == 1
        err = capsys.readouterr().err
        assert f"results store {store}: cannot store a run (database or disk is full)" in err, err
        assert "--resume runs the rest" in err and "Traceback" not in err
        kept = sf.load_results(store)
        assert 0 < len(kept) < 20 and set(kept["status"]) == {"ok"}
        assert not [p.name for p in mnt.iterdir() if p.name.endswith(".tmp")]
        # an export on the full disk: refused, no partial file
        fill(mnt, 0, "filler2")
        assert sweep("--store", str(store), "--export", str(mnt / "runs.json")) == 1
        assert "cannot write" in capsys.readouterr().err
        (mnt / "filler2").unlink()
        assert sorted(p.name for p in mnt.iterdir() if p.name != "filler") in (
            ["s.sqlite"], ["s.sqlite", "s.sqlite-shm", "s.sqlite-wal"])
        # room again: --resume runs the rest, the finished runs are not run again
        (mnt / "filler").unlink()
        assert sweep(*grid, "--store", str(store), "--resume") == 0
        after = sf.load_results(store).set_index("key")
        assert len(after) == 20 and set(after["status"]) == {"ok"}
        assert (after.loc[kept["key"], "finished_at"].to_numpy() == kept["finished_at"].to_numpy()).all()


def test_a_full_disk_before_the_first_run_leaves_no_store(tmp_path, capsys):
    with tmpfs(tmp_path / "full", "1m") as mnt:
        fill(mnt, 0)
        assert sweep(*GRID, "--store", str(mnt / "s.sqlite")) != 0
        err = capsys.readouterr().err
        assert "s.sqlite" in err and "Traceback" not in err
        assert [p.name for p in mnt.iterdir()] == ["filler"]


@pytest.mark.parametrize("leave", [0, 6 * 1024])
def test_bench_out_on_a_full_disk_fails_clearly_without_partial_files(tmp_path, capsys, leave):
    with tmpfs(tmp_path / "full", "1m") as mnt:
        (mnt / "bench.md").write_text("an earlier report\n")
        fill(mnt, leave)
        code = main(["bench", "--scenario", "paper-exp", "--law", "reduced", "--backend", "analytic", "--duration",
                     "0.05", "--jobs", "1", "--out", str(mnt)])
        err = capsys.readouterr().err
        assert code == 1 and f"cannot write the outputs into {mnt}" in err and "no partial file" in err, err
        names = sorted(p.name for p in mnt.iterdir())
        assert (mnt / "bench.md").read_text() == "an earlier report\n"  # unchanged, not half-written
        assert all(n in ("filler", "bench.md", "bench.csv", "bench.columns.csv", "bench.json") for n in names), names
        assert all((mnt / n).stat().st_size > 0 for n in names)


def test_bench_out_writes_whole_files(tmp_path):
    out = tmp_path / "out"
    assert main(["bench", "--scenario", "paper-exp", "--law", "reduced", "--backend", "analytic", "--duration",
                 "0.05", "--jobs", "1", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["bench.columns.csv", "bench.csv", "bench.json", "bench.md"]
    assert oct((out / "bench.md").stat().st_mode & 0o777) == oct(0o666 & ~_umask())
    shutil.rmtree(out)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_a_sweep_that_stored_no_run_removes_the_store_it_created(tmp_path, capsys, monkeypatch):
    def no_room(self, *args, **kwargs):
        raise sf.StoreError(self.path, "cannot store a run (database or disk is full)")

    monkeypatch.setattr(ResultStore, "put", no_room)
    assert sweep(*GRID, "--store", str(tmp_path / "s.sqlite")) == 1
    assert "no run was stored" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_two_writers_on_one_store_keep_it_whole_and_the_last_to_close_leaves_a_single_file(tmp_path, valid_store):
    path = tmp_path / "s.sqlite"
    path.write_bytes(valid_store[0])
    ident = {"scenario": "paper-exp", "law": "reduced", "backend": "analytic", "params": {}, "seed": None}
    first, second = ResultStore(path), ResultStore(path)
    second.put("a", ident, "ok", metrics={"switches": 1})
    second.close()
    first.put("b", ident, "ok", metrics={"switches": 2})
    assert len(sf.load_results(path)) == len(valid_store[1]) + 2
    first.close()
    rows = sf.load_results(path)
    assert list(rows["key"])[-2:] == ["a", "b"] and list(rows["switches"])[-2:] == [1, 2]
    assert path.read_bytes()[18:20] == b"\x01\x01" and sorted(p.name for p in tmp_path.iterdir()) == ["s.sqlite"]
