"""``safetyfilter run``: metrics table or JSON, the figure, bad names."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from safetyfilter import bench
from safetyfilter.cli import main
from safetyfilter.metrics import METRIC_NAMES

ROOT = Path(__file__).resolve().parent.parent


def test_run_prints_every_metric_as_json(capsys):
    assert main(["run", "corner", "--law", "conventional", "--duration", "1", "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scenario"] == "corner" and out["law"] == "conventional" and out["backend"] == "analytic"
    assert set(METRIC_NAMES) - set(bench.MIXED_UNITS) <= set(out) and not set(bench.MIXED_UNITS) & set(out)
    assert out["switches"] > 0 and out["failures"] == 0
    assert set(out["rows"]) == {"box.x_min", "box.y_min", "box.z_min", "box.x_max", "box.y_max", "box.z_max",
                                "cone.angle", "cone.far"}
    assert {r["unit"] for lab, r in out["rows"].items() if lab.startswith("box.")} == {"m"}
    assert out["rows"]["cone.angle"]["unit"] == "rad"
    assert out["params"]["M_p"] == 10.0
    assert out["columns"]["overshoot_pos_mm"]["unit"] == "mm" and out["columns"]["tv_u_lin"]["meaning"]
    assert out["columns"]["tv_u_lin"]["unit"] == "m/s^3" and out["columns"]["intervention_rot"]["unit"] == "rad/s^2"


def test_run_measures_its_cell_as_the_bench_does(capsys):
    """`run` and `bench` share one function: the same cell gives the same metrics (step times aside)."""
    assert main(["run", "corner", "--law", "reduced", "--backend", "qp:daqp", "--duration", "1",
                 "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    row = bench.run_case(bench.Case("corner", "reduced", "qp:daqp"), duration=1.0)
    timing = {"step_us_median", "step_us_p99", "step_us_max", "wall_s"}
    shared = (set(row) & set(out)) - timing
    assert {"switches", "tv_u_lin", "tv_u_rot", "intervention_lin", "overshoot_pos_mm", "overshoot_pos_row",
            "overshoot_actual_pos_mm", "statuses", "unmet"} <= shared
    assert {k: out[k] for k in shared} == {k: row[k] for k in shared}


@pytest.mark.slow
def test_run_table_and_plot(tmp_path, capsys):
    fig = tmp_path / "run.png"
    assert main(["run", "paper-sim", "--law", "reduced", "--duration", "0.5", "--plot", str(fig)]) == 0
    text = capsys.readouterr().out
    assert "switches" in text and "overshoot_actual" in text and "cone.angle" in text
    assert fig.stat().st_size > 10_000 and fig.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(("args", "bad", "choice"), [
    (["run", "nope"], "nope", "paper-sim"),
    (["run", "corner", "--law", "fast"], "fast", "reduced-paper"),
    (["run", "corner", "--backend", "qp:nosuch"], "qp:nosuch", "analytic"),
    (["run", "corner", "--format", "xml"], "xml", "json"),
    (["run", "corner", "--seed", "3"], "seed", "duration"),
])
def test_bad_names_exit_non_zero_naming_the_value_and_the_choices(args, bad, choice, capsys):
    assert main(args) != 0
    err = capsys.readouterr().err
    assert bad in err and choice in err


@pytest.mark.slow
def test_the_command_line_entry_point_exits_non_zero_on_a_bad_scenario():
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run([sys.executable, "-m", "safetyfilter", "run", "nope"], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=120)
    assert proc.returncode == 2 and "nope" in proc.stderr and "corner" in proc.stderr


@pytest.mark.slow
def test_a_closed_output_pipe_ends_quietly():
    # `safetyfilter list | head -1`: the reader leaves; no BrokenPipeError traceback on stderr
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "safetyfilter.harness.cli", "list"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()  # before the command writes: every write meets a closed pipe
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 1
    assert "Traceback" not in err and "BrokenPipeError" not in err
