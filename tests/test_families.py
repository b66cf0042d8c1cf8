"""The families suite: laws x perturbations x scenarios, episodes, qp:daqp."""

import json

from safetyfilter.harness import bench, cli, suites


def test_the_suite_is_the_issue_grid():
    s = bench.suite("families")
    assert s.scenarios == ("paper-exp", "panda-box", "panda-clutter", "panda-hand") and s.backends == ("qp:daqp",)
    assert s.laws == ("conventional", "reduced", "discrete", "ecbf", "dcbf") == suites.FAMILY_LAWS
    assert [bench.Case("x", "l", "b", tuple(sorted({"delay": 0, "noise": 0.0, "model_error": 0.0, **p}.items())))
            .perturbation for p in s.perturbations] == ["none", "delay=2", "noise=0.001", "model_error=0.2"]
    assert s.episodes >= 5 and set(s.durations) == set(s.scenarios)
    cases = bench.expand(s.scenarios, s.laws, s.backends, s.perturbations, s.durations)
    assert len(cases) == 4 * 5 * 4 and {dict(c.options)["duration"] for c in cases} == {6.0, 5.0, 2.0}


def test_a_short_families_run_through_the_cli(capsys):
    assert cli.main(["bench", "--suite", "families", "--law", "reduced", "--duration", "0.3", "--episodes", "2",
                     "--jobs", "1", "--format", "json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    rows = doc["rows"]
    assert [(r["scenario"], r["perturbation"]) for r in rows] == [
        (s, p) for s in ("paper-exp", "panda-box", "panda-clutter", "panda-hand")
        for p in ("none", "delay=2", "noise=0.001", "model_error=0.2")]
    assert all(r["n_episodes"] == 2 and r["error"] == "" for r in rows)
    assert all(e["steps"] == 300 for r in rows for e in r["episodes"])  # --duration wins over the suite's
    assert "perturbations" in doc["header"] and "episodes" in doc["header"]


def test_every_law_of_the_suite_is_registered():
    import safetyfilter as sf

    assert set(suites.FAMILY_LAWS) <= set(sf.LAW_NAMES)
    bench.resolve(bench.suite("families"), None, None, None)  # names checked: no error
