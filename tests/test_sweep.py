"""Sweeps in this process: the grid, parameter resolution, the results store, resume, and the checks made before
the first run (``safetyfilter sweep``, ``bench``, ``run``). The Dask paths with real processes are in
``test_sweep_dask.py``."""

from __future__ import annotations

import csv
import json
import math
import sqlite3
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.harness import preflight
from safetyfilter.harness.cli import main
from safetyfilter.harness.store import SCHEMA_VERSION, ResultStore, export, run_key
from safetyfilter.harness.sweep import expand, parse_param, resolve_params, takes_seed

TIMINGS = ("step_us_median", "step_us_p99", "step_us_max", "wall_s", "finished_at")
FAST = ["--scenario", "paper-exp", "--duration", "0.05", "--jobs", "1"]


def sweep(*args: str) -> int:
    return main(["sweep", *args])


def untimed(rows):
    return [{k: v for k, v in r.items() if k not in TIMINGS} for r in rows]


# --- parameters and the grid -----------------------------------------------------------------------------------

values = st.one_of(st.integers(-1000, 1000), st.floats(-1e3, 1e3, allow_nan=False).filter(lambda x: x != int(x)),
                   st.sampled_from(["pd", "perfect", "true", "null"]))


@given(name=st.from_regex(r"[a-z][a-z_]{0,10}", fullmatch=True), vals=st.lists(values, min_size=1, max_size=5))
def test_parse_param_round_trips_json_values(name, vals):
    texts = [json.dumps(v) if not isinstance(v, str) else v for v in vals]
    if len(set(texts)) != len(texts):
        with pytest.raises(ValueError, match="repeated"):
            parse_param(f"{name}={','.join(texts)}")
        return
    got_name, got = parse_param(f"{name}={','.join(texts)}")
    assert got_name == name
    assert list(got) == [json.loads(t) if t not in ("pd", "perfect") else t for t in texts]


@pytest.mark.parametrize("text", ["n", "=1", "n=", "n=1,,2", "n=1,1"])
def test_parse_param_refuses_malformed(text):
    with pytest.raises(ValueError, match="--param"):
        parse_param(text)


@settings(max_examples=30, deadline=None)
@given(n=st.lists(st.integers(2, 20), min_size=1, max_size=3, unique=True),
       g=st.lists(st.floats(0.05, 0.95), min_size=1, max_size=3, unique=True),
       laws=st.lists(st.sampled_from(["reduced", "reduced-paper"]), min_size=1, max_size=2, unique=True),
       scen=st.lists(st.sampled_from(["paper-exp", "paper-sim", "corner"]), min_size=1, max_size=3, unique=True),
       seed=st.integers(0, 2**31), episodes=st.integers(1, 4))
def test_grid_is_the_full_product_with_unique_keys(n, g, laws, scen, seed, episodes):
    params = resolve_params([("n", tuple(n)), ("g", tuple(g))], scen, laws, ["analytic"])
    assert [p.qualified for p in params] == ["law.n", "law.g"]
    runs = expand(scen, laws, ["analytic"], params, seed, episodes)
    per_scenario = {s: len(laws) * len(n) * len(g) * (episodes if takes_seed(s) else 1) for s in scen}
    assert len(runs) == sum(per_scenario.values())
    assert len({r.key for r in runs}) == len(runs)
    for r in runs:
        assert r.law_params["n"] in n and r.law_params["g"] in g
        if takes_seed(r.scenario):
            assert seed <= r.seed < seed + episodes
            assert r.scenario_options["seed"] == r.seed
        else:
            assert r.seed is None and "seed" not in r.scenario_options


def test_parameter_names_resolve_to_law_backend_or_scenario():
    p = resolve_params([("max_force", (40, 80)), ("rcond", (1e-9,)), ("gamma_min", (-100,))], ["paper-exp"],
                       ["reduced", "discrete"], ["analytic"])
    assert [q.qualified for q in p] == ["scenario.max_force", "backend.rcond", "law.gamma_min"]
    assert resolve_params([("law.n", (2,))], ["paper-exp"], ["reduced"], ["analytic"])[0].qualified == "law.n"


@pytest.mark.parametrize(("spec", "laws", "message"), [
    ("nope", ["reduced"], r"unknown parameter 'nope'; valid parameters: law 'reduced': n, g, gamma_min"),
    ("n", ["reduced", "conventional"], r"not taken by law 'conventional'"),
    ("scenario.n", ["reduced"], r"unknown parameter 'n'"),
    ("seed", ["reduced"], r"--seed and --episodes"),
])
def test_unknown_or_partial_parameters_are_refused_naming_the_valid_ones(spec, laws, message):
    with pytest.raises(ValueError, match=message):
        resolve_params([(spec, (2,))], ["paper-exp"], laws, ["analytic"])


# --- the store -------------------------------------------------------------------------------------------------

metric_values = st.one_of(st.floats(allow_nan=True, allow_infinity=False), st.integers(-10**6, 10**6),
                          st.text(max_size=8))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(entries=st.lists(st.tuples(st.integers(0, 50), st.sampled_from(["ok", "failed", "lost"]),
                                  st.dictionaries(st.sampled_from(["tv_u_lin", "switches", "statuses"]),
                                                  metric_values)),
                        min_size=1, max_size=8, unique_by=lambda e: e[0]))
def test_store_round_trips_every_run_through_csv_and_json(tmp_path_factory, entries):
    path = tmp_path_factory.mktemp("store") / "s.sqlite"
    with ResultStore(path) as store:
        for seed, status, metrics in entries:
            ident = {"scenario": "paper-exp", "law": "reduced", "backend": "analytic", "params": {"law.n": 3},
                     "seed": seed}
            store.put(run_key(**ident), ident, status, "boom" if status != "ok" else "", metrics, 0.1)
    rows = sf.load_results(path)
    records = rows.to_dict("records") if hasattr(rows, "to_dict") else rows
    assert len(records) == len(entries)
    for rec, (seed, status, metrics) in zip(records, entries, strict=True):
        assert (rec["seed"], rec["status"], rec["law.n"]) == (seed, status, 3)
        assert rec["schema_version"] == SCHEMA_VERSION and rec["version"] == sf.__version__
        for k, v in metrics.items():
            got = rec[k]
            assert (isinstance(v, float) and math.isnan(v) and math.isnan(got)) or got == v
    with ResultStore(path) as store:
        plain = store.rows()
    out = export(plain, path.with_suffix(".json"))
    doc = json.loads(out.read_text())
    assert doc["schema_version"] == SCHEMA_VERSION and len(doc["rows"]) == len(entries)
    with export(plain, path.with_suffix(".csv")).open(newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [int(r["seed"]) for r in table] == [e[0] for e in entries]
    for r, (_, _, metrics) in zip(table, entries, strict=True):
        for k, v in metrics.items():
            assert r[k] == ("" if isinstance(v, float) and math.isnan(v) else str(v))
    # the database holds strict JSON (no NaN token), which SQLite's own JSON functions read
    with sqlite3.connect(path) as db:
        for (metrics_text,) in db.execute("SELECT metrics FROM runs"):
            json.loads(metrics_text, parse_constant=lambda name: pytest.fail(f"{name} in the stored JSON"))
        assert db.execute("SELECT count(*) FROM runs WHERE json_valid(metrics)").fetchone()[0] == len(entries)


def test_load_results_without_pandas_is_a_list_of_dicts(tmp_path, monkeypatch):
    assert sweep(*FAST, "--store", str(tmp_path / "s.sqlite")) == 0
    monkeypatch.setitem(sys.modules, "pandas", None)
    rows = sf.load_results(tmp_path / "s.sqlite")
    assert isinstance(rows, list) and rows[0]["status"] == "ok" and rows[0]["scenario.duration"] == 0.05


def test_load_results_refuses_a_missing_or_foreign_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        sf.load_results(tmp_path / "none.sqlite")
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as db:
        db.execute("CREATE TABLE x (a)")
    with pytest.raises(ValueError, match="without the tables of a results store"):
        sf.load_results(other)
    (tmp_path / "text.sqlite").write_text("not a database at all, not at all" * 10)
    with pytest.raises(sf.StoreError, match=r"text\.sqlite: not a SQLite file"):
        sf.load_results(tmp_path / "text.sqlite")


# --- sweeps through the CLI ------------------------------------------------------------------------------------

def test_sweep_is_reproducible_and_resume_runs_only_the_missing(tmp_path, capsys):
    a, b = str(tmp_path / "a.sqlite"), str(tmp_path / "b.sqlite")
    grid = [*FAST, "--param", "n=2,4", "--episodes", "2", "--seed", "7"]
    assert sweep(*grid, "--store", a) == 0
    assert sweep(*grid, "--store", b) == 0
    ra, rb = sf.load_results(a), sf.load_results(b)
    assert len(ra) == 4
    assert untimed(ra.to_dict("records")) != [] and \
        [{k: v for k, v in r.items() if k != "key"} for r in untimed(ra.to_dict("records"))] == \
        [{k: v for k, v in r.items() if k != "key"} for r in untimed(rb.to_dict("records"))]
    assert sorted(ra["seed"]) == [7, 7, 8, 8]
    capsys.readouterr()
    # a store is added to only with --resume; resume with more episodes runs only the new seeds
    assert sweep(*grid, "--store", a) == 2
    assert "already holds this grid (4 of its 4 runs stored): pass --resume" in capsys.readouterr().err
    grid3 = [*FAST, "--param", "n=2,4", "--episodes", "3", "--seed", "7"]
    assert sweep(*grid3, "--store", a, "--resume") == 0
    assert "2 runs done (2 ok, 0 failed, 0 lost), 4 already in the store, of 6" in capsys.readouterr().err
    after = sf.load_results(a)
    assert len(after) == 6
    first = ra.set_index("key")["finished_at"]
    assert (after.set_index("key").loc[first.index, "finished_at"] == first).all()  # not run twice


def test_a_failed_run_is_stored_with_its_error_and_retried_only_when_asked(tmp_path, capsys):
    store = str(tmp_path / "f.sqlite")
    grid = [*FAST, "--backend", "qp:daqp", "--param", "u_min=[-100],[-200]", "--store", store]
    assert sweep(*grid) == 1  # every run failed: said, and the status says so
    rows = sf.load_results(store)
    assert list(rows["status"]) == ["failed", "failed"]
    assert all("u_min must be a scalar or have shape (6,)" in e for e in rows["error"])
    capsys.readouterr()
    assert sweep(*grid, "--resume") == 1
    assert "0 runs done" in capsys.readouterr().err
    assert (sf.load_results(store)["finished_at"] == rows["finished_at"]).all()
    assert sweep(*grid, "--resume", "--retry-failed") == 1
    assert "2 runs done (0 ok, 2 failed, 0 lost), 0 already" in capsys.readouterr().err


def test_export_only_and_out_write_the_table(tmp_path):
    store = tmp_path / "s.sqlite"
    assert sweep(*FAST, "--store", str(store), "--out", str(tmp_path / "o"), "--name", "grid") == 0
    assert json.loads((tmp_path / "o" / "grid.json").read_text())["rows"][0]["status"] == "ok"
    assert sweep("--store", str(store), "--export", str(tmp_path / "e.csv")) == 0
    assert (tmp_path / "e.csv").read_text().splitlines()[0].startswith("scenario,law,backend")


@pytest.mark.parametrize(("args", "message"), [
    (["--duration", "-1"], "--duration must be a finite number of seconds > 0, got -1"),
    (["--duration", "0"], "--duration must be a finite number of seconds > 0"),
    (["--seed", "-1"], "--seed must be an integer >= 0, got -1"),
    (["--episodes", "0"], "--episodes must be an integer >= 1"),
    (["--param", "nope=1"], "unknown parameter 'nope'; valid parameters: law 'reduced': n, g, gamma_min"),
    (["--param", "n=1"], "n must be an integer >= 2"),
    (["--param", "plant_kind=pd,wobbly"], "plant_kind"),
    (["--name", "../x", "--out", "OUT"], "--name must be a plain file name"),
    (["--export", "x.txt"], "--export x.txt: the file must end in .csv or .json"),
    (["--scheduler", "localhost"], "scheduler must be tcp://HOST:PORT"),
    (["--law", "nope"], "unknown law 'nope'"),
])
def test_bad_sweep_arguments_fail_before_any_run(tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    args = [str(tmp_path / "out") if a == "OUT" else a for a in args]
    assert sweep("--scenario", "paper-exp", "--jobs", "1", "--store", str(tmp_path / "s.sqlite"), *args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "s.sqlite").exists()  # nothing ran, nothing stored


def test_store_and_out_must_be_writable_before_any_run(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert sweep(*FAST, "--store", str(blocker / "s.sqlite")) == 2
    assert "--store" in capsys.readouterr().err
    assert sweep(*FAST, "--out", str(blocker / "dir"), "--store", str(tmp_path / "s.sqlite")) == 2
    assert "--out" in capsys.readouterr().err and not (tmp_path / "s.sqlite").exists()


# --- bench and run: the same checks before the first run -----------------------------------------------------

@pytest.mark.parametrize(("args", "message"), [
    (["--duration", "-1"], "--duration must be a finite number of seconds > 0, got -1"),
    (["--seed", "-1"], "--seed must be an integer >= 0, got -1"),
    (["--out", "OUT", "--name", "../x"], "--name must be a plain file name"),
    (["--out", "BLOCKED"], "--out"),
])
def test_bad_bench_arguments_fail_before_the_grid(tmp_path, capsys, args, message):
    (tmp_path / "file").write_text("")
    args = [str(tmp_path / "out") if a == "OUT" else str(tmp_path / "file" / "d") if a == "BLOCKED" else a
            for a in args]
    assert main(["bench", "--scenario", "corner", "--law", "reduced", "--backend", "analytic", "--jobs", "1",
                 *args]) == 2
    captured = capsys.readouterr()
    assert message in captured.err and captured.out == ""  # no report: nothing ran
    assert not (tmp_path / "x.md").exists()


@settings(max_examples=15, deadline=None)
@given(value=st.one_of(st.floats(max_value=0), st.just(math.inf), st.just(math.nan)))
def test_preflight_duration_refuses_every_non_positive_or_non_finite(value):
    with pytest.raises(ValueError, match="--duration"):
        preflight.duration(value)


@given(value=st.integers(max_value=-1))
def test_preflight_seed_refuses_every_negative(value):
    with pytest.raises(ValueError, match="--seed must be an integer >= 0"):
        preflight.seed(value)


@given(value=st.one_of(st.just(""), st.just("."), st.just(".."), st.text(min_size=1, max_size=6).map(
    lambda t: t + "/" + t)))
def test_preflight_name_refuses_anything_that_leaves_the_directory(value):
    with pytest.raises(ValueError, match="--name"):
        preflight.name(value)


@pytest.mark.parametrize(("plot", "message"), [("NODIR/x.png", "does not exist"), ("x.nope", "unknown figure type")])
def test_run_plot_to_a_bad_path_fails_before_simulating(tmp_path, capsys, plot, message):
    path = str(tmp_path / plot.replace("NODIR", "missing"))
    assert main(["run", "paper-sim", "--plot", path]) == 2
    captured = capsys.readouterr()
    assert "--plot" in captured.err and message in captured.err and captured.out == ""


@pytest.mark.parametrize("args", [["--duration", "-1"], ["--seed", "-2"]])
def test_run_refuses_a_bad_duration_or_seed(capsys, args):
    assert main(["run", "paper-exp", *args]) == 2
    assert args[0] in capsys.readouterr().err


# --- progress -------------------------------------------------------------------------------------------------

@given(ok=st.integers(0, 50), failed=st.integers(0, 50), lost=st.integers(0, 5), left=st.integers(0, 50))
def test_progress_bar_shows_done_failed_rate_and_time_left_on_a_terminal_only(ok, failed, lost, left):
    import io
    from unittest import mock

    from rich.console import Console

    from safetyfilter.harness.sweep import Summary, progress_bar

    total = ok + failed + lost + left
    with mock.patch.object(sys.stderr, "isatty", return_value=False):
        assert progress_bar(total) == (None, None)  # quiet when stderr is not a terminal
    with mock.patch.object(sys.stderr, "isatty", return_value=True):
        bar, update = progress_bar(total)
    update(Summary(total=total, ok=ok, failed=failed, lost=lost))
    console = Console(file=io.StringIO(), width=200)
    console.print(bar.make_tasks_table(bar.tasks))
    text = console.file.getvalue()
    assert f"{ok + failed + lost}/{total}" in text and f"{failed + lost} failed" in text
    assert "runs/min" in text and "left" in text


@given(params=st.dictionaries(st.sampled_from(["law.n", "law.g", "scenario.max_force", "backend.rcond"]),
                              st.integers(0, 100), max_size=4), seed=st.one_of(st.none(), st.integers(0, 10**6)))
def test_run_key_does_not_depend_on_the_order_of_the_parameters(params, seed):
    reordered = dict(reversed(list(params.items())))
    assert run_key("paper-exp", "reduced", "analytic", params, seed) == \
        run_key("paper-exp", "reduced", "analytic", reordered, seed)
    if params:
        changed = {k: v + 1 for k, v in params.items()}
        assert run_key("paper-exp", "reduced", "analytic", changed, seed) != \
            run_key("paper-exp", "reduced", "analytic", params, seed)
