"""Every result records the engine that ran the filter, and ``--engine`` chooses it: ``simulate``'s
``Trajectory.meta["engine"]``, the bench rows (every format), ``safetyfilter run``'s report and the sweep's
stored rows. A step of the compiled engine is made to raise here (``no_compiled_steps``), so a run that
succeeds with ``--engine numpy`` is one the numpy engine ran."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

import safetyfilter as sf
from safetyfilter import engine as engines
from safetyfilter.harness import bench, episodes
from safetyfilter.harness.cli import main
from safetyfilter.harness.store import ResultStore
from safetyfilter.harness.sweep import Run

FAST = ["--scenario", "corner", "--law", "reduced", "--backend", "analytic", "--duration", "0.2", "--jobs", "1"]
needs_core = pytest.mark.skipif(not engines.available(), reason="the compiled core is not built here")


@pytest.fixture
def no_compiled_steps(monkeypatch):
    """A compiled step raises: a run that needs one fails, one on the numpy engine does not."""

    def refuse(self, state, u_nom, out):
        raise RuntimeError("a compiled step ran")

    monkeypatch.setattr(sf.SafetyFilter, "_step_compiled", refuse)


class OwnLaw(sf.ChatteringReduction):
    """A subclass of a built-in law: the compiled core does not take it for the built-in one."""


@needs_core
@pytest.mark.parametrize("engine, ran", [("auto", "compiled"), ("compiled", "compiled"), ("numpy", "numpy")])
def test_simulate_records_the_engine_that_ran(engine, ran):
    traj = sf.simulate("corner", law="reduced", backend="analytic", duration=0.05, engine=engine)
    assert traj.meta["engine"] == ran


def test_simulate_on_numpy_runs_no_compiled_step(no_compiled_steps):
    traj = sf.simulate("corner", law="reduced", duration=0.05, engine="numpy")
    assert traj.meta["engine"] == "numpy" and set(traj.status) <= {"ok", "corrected"}


def test_simulate_says_auto_fell_back_and_refuses_compiled_for_a_part_it_does_not_run():
    scen = sf.scenarios.get("corner", duration=0.05)
    assert sf.simulate(scen, law=OwnLaw(dt=scen.dt), engine="auto").meta["engine"] == "numpy"
    with pytest.raises(sf.ConfigurationError, match=r"engine='compiled' does not run the law \(OwnLaw\)"):
        sf.simulate(scen, law=OwnLaw(dt=scen.dt), engine="compiled")
    with pytest.raises(sf.ConfigurationError, match="engine must be one of"):
        sf.simulate(scen, engine="fast")


@needs_core
def test_both_engines_simulate_the_same_commands():
    a = sf.simulate("corner", law="reduced", duration=0.2, engine="compiled")
    b = sf.simulate("corner", law="reduced", duration=0.2, engine="numpy")
    np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-12)
    assert list(a.status) == list(b.status)


@needs_core
def test_run_reports_the_engine(capsys):
    assert main(["run", "corner", "--duration", "0.2", "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["engine"] == out["params"]["engine"] == "compiled"
    assert main(["run", "corner", "--duration", "0.2"]) == 0
    assert "\nengine    compiled\n" in capsys.readouterr().out


def test_run_with_engine_numpy_runs_the_numpy_engine(no_compiled_steps, capsys):
    assert main(["run", "corner", "--duration", "0.2", "--format", "json", "--engine", "numpy"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["engine"] == out["params"]["engine"] == "numpy" and out["failures"] == 0
    assert "engine" not in out["columns"]  # a key of the run, not one of its metrics


@needs_core
def test_the_compiled_steps_really_are_refused_here(no_compiled_steps):
    with pytest.raises(RuntimeError, match="a compiled step ran"):
        sf.simulate("corner", duration=0.05, engine="auto")


@pytest.mark.parametrize("command", [["run", "corner"], ["bench", *FAST], ["sweep", *FAST]])
def test_a_bad_engine_is_refused_naming_the_choices(command, capsys, tmp_path):
    extra = ["--store", str(tmp_path / "s.sqlite")] if command[0] == "sweep" else []
    assert main([*command, *extra, "--engine", "gpu"]) == 2
    assert "unknown engine 'gpu'; choose one of auto, compiled, numpy" in capsys.readouterr().err
    assert not (tmp_path / "s.sqlite").exists()


@needs_core
def test_bench_rows_carry_the_engine_in_every_format(capsys):
    assert main(["bench", *FAST, "--format", "json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [r["engine"] for r in report["rows"]] == ["compiled"]
    assert "engine" in report["columns"] and "engine" in report["header"]
    assert main(["bench", *FAST, "--format", "csv", "--engine", "numpy"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert [r["engine"] for r in rows] == ["numpy"]
    for fmt in ("table", "markdown"):
        assert main(["bench", *FAST, "--format", fmt, "--engine", "numpy"]) == 0
        text = capsys.readouterr().out
        assert "engine" in text and "numpy" in text


def test_bench_with_engine_numpy_runs_the_numpy_engine(no_compiled_steps, capsys):
    assert main(["bench", *FAST, "--format", "json", "--engine", "numpy"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["rows"]
    assert row["engine"] == "numpy" and row["error"] == ""


def test_a_failed_bench_run_shows_the_requested_engine():
    row = bench.run_case(bench.Case("corner", "reduced", "analytic", (("duration", -1.0),), "numpy"))
    assert row["error"] and row["engine"] == "numpy"


def test_a_summary_of_episodes_names_each_engine_that_ran():
    rows = [{"scenario": "s", "law": "l", "backend": "b", "engine": e, "switches": 1, "error": "", "seed": i,
             "episode": i} for i, e in enumerate(["compiled", "compiled", "numpy"])]
    assert episodes.summarize(rows[:2])["engine"] == "compiled"
    assert episodes.summarize(rows)["engine"] == "compiled, numpy"


def test_sweep_stores_the_engine_with_every_run(no_compiled_steps, tmp_path, capsys):
    store = tmp_path / "s.sqlite"
    assert main(["sweep", *FAST, "--store", str(store), "--engine", "numpy", "--format", "json"]) == 0
    table = json.loads(capsys.readouterr().out)
    assert [r["engine"] for r in table["rows"]] == ["numpy"]
    (row,) = sf.load_results(store).to_dict("records")
    assert row["engine"] == "numpy" and row["status"] == "ok"


def test_a_store_without_engines_still_reads_and_a_resume_says_which_runs_ran_elsewhere(tmp_path, capsys):
    """A store written before the engine was recorded: its runs read (no engine), and a resume with
    ``--engine numpy`` that keeps them says so."""
    store = tmp_path / "old.sqlite"
    run = Run("corner", "reduced", "analytic", (("scenario.duration", 0.2),), None)
    with ResultStore(store) as db:
        db.claim([run.key])
        db.put(run.key, run.identity(), "ok", "", {"switches": 3, "violation_time": 0.0}, 0.1)
    (row,) = sf.load_results(store).to_dict("records")
    assert "engine" not in row and row["switches"] == 3
    assert main(["sweep", *FAST, "--store", str(store), "--resume", "--engine", "numpy"]) == 0
    err = capsys.readouterr().err
    assert "1 of the stored runs in the table did not run on --engine numpy" in err
