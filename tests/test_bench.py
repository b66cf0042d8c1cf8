"""The benchmark CLI end to end (subprocess), its formats, its outputs and its errors."""

import csv
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from safetyfilter import bench
from safetyfilter.metrics import METRIC_NAMES

ROOT = Path(__file__).resolve().parent.parent
SMALL = ["--scenario", "corner", "--law", "conventional", "--law", "reduced", "--backend", "analytic",
         "--duration", "1.0", "--jobs", "1"]
KEYS = {"scenario", "law", "backend", "switches", "tv_u_lin", "tv_u_rot", "hfc_lin", "hfc_rot", "overshoot_pos_mm",
        "overshoot_actual_pos_mm", "overshoot_rot_mrad", "violation_time", "intervention_lin", "intervention_rot",
        "step_us_median", "step_us_p99", "failures", "max_unmet_pos", "max_unmet_rot"}


def cli(*args, check=True):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "safetyfilter", *args], capture_output=True, text=True, env=env,
                          cwd=ROOT, timeout=300)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["table", "markdown", "csv", "json"])
def test_bench_every_format_end_to_end(fmt):
    out = cli("bench", *SMALL, "--format", fmt).stdout
    if fmt == "json":
        rows = json.loads(out)["rows"]
        assert len(rows) == 2 and KEYS <= set(rows[0])
        assert [r["law"] for r in rows] == ["conventional", "reduced"] and rows[0]["error"] == ""
        assert rows[0]["switches"] > 10 * rows[1]["switches"]  # the reduction chatters less, even in 1 s
    elif fmt == "csv":
        rows = list(csv.DictReader(io.StringIO(out)))
        assert len(rows) == 2 and KEYS <= set(rows[0])
    else:
        needles = ("date:", "machine:", "python:", "packages:", "jobs: 1", "corner")
        if fmt == "markdown":  # full; the default table leaves the settings to --full
            needles += ("law reduced:", "backend analytic:")
        for needle in needles:
            assert needle in out
        assert "\x1b[" not in out  # no progress bar or colour in the output


@pytest.mark.slow
def test_bench_out_writes_md_csv_json_and_plots(tmp_path):
    proc = cli("bench", *SMALL, "--out", str(tmp_path), "--name", "small", "--plots")
    for ext in ("md", "csv", "columns.csv", "json"):
        assert (tmp_path / f"small.{ext}").stat().st_size > 0
    assert (tmp_path / "corner.png").stat().st_size > 10_000
    assert "machine:" in (tmp_path / "small.md").read_text() and "wrote" in proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize("args, needle", [
    (["--backend", "qp:nosuch"], "qp:nosuch"),
    (["--scenario", "nope"], "unknown scenario 'nope'; choose one of paper-sim"),
    (["--law", "fast"], "unknown law 'fast'; choose one of conventional"),
    (["--format", "xml"], "unknown format 'xml'"),
    (["--suite", "huge"], "unknown suite 'huge'; choose one of default"),
    (["--jobs", "0"], "--jobs must be >= 1"),
    (["--plots"], "--plots needs --out"),
])
def test_bench_bad_names_exit_non_zero_naming_the_value(args, needle):
    proc = cli("bench", *args, check=False)
    assert proc.returncode != 0 and needle in proc.stderr and proc.stdout == ""


@pytest.mark.slow
def test_list_names_scenarios_laws_backends_and_suites():
    out = cli("list").stdout
    for needle in ("scenarios:", "paper-sim", "laws:", "discrete", "backends", "analytic", "qp:daqp", "suites:",
                   "default"):
        assert needle in out


def test_a_failing_run_is_a_row_not_a_crash(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr("safetyfilter.sim.simulate", broken)
    row = bench.run_case(bench.Case("corner", "reduced", "analytic"), duration=0.1)
    assert row["error"] == "RuntimeError: solver exploded"
    # NaN: no number pretends to be a result (and no unit-mixing overshoot is carried)
    assert all(row[name] != row[name] for name in METRIC_NAMES if name not in bench.MIXED_UNITS)
    assert not set(bench.MIXED_UNITS) & set(row)


@pytest.mark.slow
def test_grid_order_and_parallel_rows_match_serial():
    cases = bench.expand(["corner"], ["conventional", "discrete"], ["analytic"])
    serial = bench.run_grid(cases, jobs=1, duration=0.2)
    parallel = bench.run_grid(cases, jobs=2, duration=0.2)
    for s, p in zip(serial, parallel, strict=True):
        keys = ("law", "switches", "overshoot_pos_mm", "overshoot_pos_row", "overshoot_actual_rot_mrad")
        assert [s[k] for k in keys] == [p[k] for k in keys]


@pytest.mark.slow
def test_machine_readable_output_survives_solvers_that_print_from_c():
    """HiGHS prints a banner to file descriptor 1 on its first solve: it must not reach the report."""
    from safetyfilter import backend_names

    if "qp:highs" not in backend_names():
        pytest.skip("HiGHS is not installed (the solvers extra)")
    for jobs in ("1", "2"):
        out = cli("bench", "--scenario", "saturation", "--law", "reduced", "--backend", "qp:highs",
                  "--backend", "analytic", "--duration", "0.5", "--jobs", jobs, "--format", "json").stdout
        rows = json.loads(out)["rows"]
        assert [r["backend"] for r in rows] == ["qp:highs", "analytic"] and rows[0]["error"] == ""
