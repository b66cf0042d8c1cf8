"""``safetyfilter run``: metrics table or JSON, the figure, bad names."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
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


def _run_json(capsys, *args):
    assert main(["run", "paper-sim", "--duration", "2", "--format", "json", *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_the_summary_says_in_words_how_deep_and_how_long_a_run_left_the_set(capsys):
    """conventional (13) on paper-sim leaves the box and the cone: depth per unit (mm, mrad), the rows, the time."""
    import safetyfilter as sf

    out = _run_json(capsys, "--law", "conventional")
    traj = sf.simulate(sf.scenarios.get("paper-sim", duration=2.0), law="conventional", backend="analytic")
    box, cone = traj.h[:, :2], traj.h[:, 2:]
    assert box.max() > 1e-9 and cone.max() > 1e-9  # the run does leave both
    rows = ("box.x_min", "box.x_max")[int(np.unravel_index(box.argmax(), box.shape)[1])]
    cone_row = ("cone.angle", "cone.far")[int(np.unravel_index(cone.argmax(), cone.shape)[1])]
    steps = int((traj.h > 1e-9).any(axis=1).sum())
    assert out["summary"]["desired"] == (f"left the set: {box.max() * 1e3:.3g} mm deep ({rows}), "
                                         f"{cone.max() * 1e3:.3g} mrad ({cone_row}), for {steps * 1e-3:.3g} s")
    assert out["overshoot_pos_mm"] == pytest.approx(box.max() * 1e3) and out["overshoot_pos_row"] == rows
    assert out["violation_time"] == pytest.approx(steps * 1e-3)
    assert out["summary"]["actual"].startswith("left the set: ")  # the PD robot yields to the push
    assert main(["run", "paper-sim", "--duration", "2", "--law", "conventional"]) == 0
    text = capsys.readouterr().out
    assert f"result    filtered trajectory {out['summary']['desired']}\n" in text
    assert f"          tracking robot {out['summary']['actual']}\n" in text


def test_the_summary_of_a_run_that_stays_in_gives_the_largest_h(capsys):
    """the exponential CBF keeps paper-sim's desired trajectory inside: the largest h per unit, in m and rad."""
    import safetyfilter as sf

    out = _run_json(capsys, "--law", "ecbf")
    traj = sf.simulate(sf.scenarios.get("paper-sim", duration=2.0), law="ecbf", backend="analytic")
    box, cone = traj.h[:, :2].max(), traj.h[:, 2:].max()
    assert box <= 0.0 and cone <= 0.0
    assert out["summary"]["desired"] == f"stayed in the set (largest h {box:.2g} m, {cone:.2g} rad)"
    assert out["violation_time"] == 0.0 and out["recovering"] == 0 and out["overshoot_pos_mm"] == 0.0
    assert {r["tolerance"] for r in out["rows"].values()} == {1e-9}
