"""Episodes with error bars: the statistics against numpy and scipy, the seeds, the report columns."""

import csv
import io
import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats

from safetyfilter.harness import bench, cli, episodes

FINITE = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@given(st.lists(FINITE, min_size=2, max_size=40))
def test_confidence95_is_the_student_t_half_width(values):
    mean, half = episodes.confidence95(values)
    x = np.array(values)
    assert mean == pytest.approx(x.mean(), rel=1e-12, abs=1e-9)
    lo, hi = stats.t.interval(0.95, x.size - 1, loc=x.mean(), scale=stats.sem(x))
    if np.isfinite(lo):
        assert half == pytest.approx((hi - lo) / 2, rel=1e-9, abs=1e-9)
    else:  # all equal: no spread
        assert half == 0.0


def test_confidence95_on_known_samples():
    mean, half = episodes.confidence95([1.0, 2.0, 3.0, 4.0])
    assert mean == 2.5
    assert half == pytest.approx(3.182446305284263 * 1.2909944487358056 / 2.0, rel=1e-12)
    mean, half = episodes.confidence95([7.0])
    assert mean == 7.0 and math.isnan(half)  # one episode: no spread to estimate
    assert math.isnan(episodes.confidence95([1.0, math.nan, 2.0])[0])
    with pytest.raises(ValueError, match="at least one"):
        episodes.confidence95([])


def test_summarize_columns():
    rows = [{"scenario": "s", "law": "l", "backend": "b", "switches": v, "overshoot_pos_row": r, "error": "",
             "episode": i, "seed": 10 + i, "wall_s": 0.5} for i, (v, r) in enumerate([(1, "box.x"), (3, "box.x"),
                                                                                      (8, "cone")])]
    out = episodes.summarize(rows)
    assert out["n_episodes"] == 3 and out["seeds"] == [10, 11, 12]
    assert out["switches_mean"] == pytest.approx(4.0)
    assert out["switches_ci95"] == pytest.approx(stats.t.ppf(0.975, 2) * np.std([1, 3, 8], ddof=1) / np.sqrt(3))
    assert out["overshoot_pos_row"] == "box.x" and out["wall_s"] == 1.5 and out["error"] == ""
    assert out["episodes"] == rows
    rows[1]["error"] = "ValueError: x"
    assert episodes.summarize(rows)["error"] == "1 of 3 episodes failed: ValueError: x"
    with pytest.raises(ValueError, match="different cells"):
        episodes.summarize([rows[0], {**rows[1], "law": "other"}])


def test_episodes_are_seeded_base_plus_i_and_summarized():
    cases = bench.expand(["paper-exp"], ["reduced"], ["qp:daqp"], durations={"paper-exp": 1.0})
    (row,) = bench.run_grid(cases, jobs=1, seed=5, episodes=3)
    assert row["seeds"] == [5, 6, 7] and [e["episode"] for e in row["episodes"]] == [0, 1, 2]
    for e in row["episodes"]:  # each episode is the plain cell with its seed
        _, alone = bench.run_cell("paper-exp", "reduced", "qp:daqp", {"seed": e["seed"], "duration": 1.0})
        assert alone["tv_u_lin"] == e["tv_u_lin"] and alone["switches"] == e["switches"]
    values = [e["tv_u_lin"] for e in row["episodes"]]
    assert len(set(values)) == 3  # the pushes are drawn anew per episode
    assert (row["tv_u_lin_mean"], row["tv_u_lin_ci95"]) == episodes.confidence95(values)
    # without --seed: from the scenario's default seed (paper-exp: 0)
    assert episodes.run_episodes("paper-exp", "reduced", "qp:daqp", 2, options={"duration": 0.3})[1]["seed"] == 1
    with pytest.raises(ValueError, match="episodes"):
        bench.run_grid(cases, episodes=0)


def test_noise_is_drawn_anew_per_episode_on_a_scenario_without_seed():
    rows = episodes.run_episodes("paper-sim", "reduced", "analytic", 2, seed=3,
                                 options={"duration": 0.5, "noise": 1e-3})
    assert [r["seed"] for r in rows] == [3, 4] and rows[0]["tv_u_lin"] != rows[1]["tv_u_lin"]
    plain = episodes.run_episodes("paper-sim", "reduced", "analytic", 2, options={"duration": 0.5})
    assert plain[0]["tv_u_lin"] == plain[1]["tv_u_lin"]  # nothing random: the same run, a zero interval
    assert episodes.summarize(plain)["tv_u_lin_ci95"] == 0.0


def _bench(capsys, *args):
    assert cli.main(["bench", "--scenario", "paper-exp", "--law", "reduced", "--backend", "qp:daqp", "--duration",
                     "0.3", "--jobs", "1", *args]) == 0
    return capsys.readouterr().out


def test_cli_episodes_json_csv_and_tables(capsys):
    doc = json.loads(_bench(capsys, "--episodes", "2", "--noise", "0.001", "--format", "json"))
    (row,) = doc["rows"]
    assert row["perturbation"] == "noise=0.001" and row["n_episodes"] == 2 and len(row["episodes"]) == 2
    assert {"switches_mean", "switches_ci95", "tv_u_lin_mean", "tv_u_lin_ci95"} <= set(row)
    assert "tv_u_lin_ci95" in doc["columns"] and "tv_u_lin" not in row
    lines = list(csv.DictReader(io.StringIO(_bench(capsys, "--episodes", "2", "--format", "csv", "--per-episode"))))
    assert [r["episode"] for r in lines] == ["0", "1"] and [r["seed"] for r in lines] == ["0", "1"]
    (line,) = csv.DictReader(io.StringIO(_bench(capsys, "--episodes", "1", "--format", "csv")))
    assert line["tv_u_lin_mean"] != "" and line["tv_u_lin_ci95"] == ""  # N = 1: no interval
    assert json.loads(_bench(capsys, "--episodes", "1", "--format", "json"))["rows"][0]["tv_u_lin_ci95"] is None
    assert " ± " in _bench(capsys, "--episodes", "2", "--format", "markdown")


def test_cli_refuses_bad_episode_flags(capsys):
    for args, word in ((["--episodes", "0"], "--episodes"), (["--per-episode"], "--per-episode"),
                       (["--delay", "-2"], "delay")):
        assert cli.main(["bench", "--scenario", "paper-exp", *args]) == 2
        assert word in capsys.readouterr().err
