"""Benchmark suites: which scenarios, laws and backends ``safetyfilter bench`` runs.

``families`` (docs/families.md) compares the laws under perturbations over seeded episodes.
The CLI's default is :data:`SUITES["default"]`: every registered scenario but :data:`WHOLE_ARM`, every law
(``LAW_NAMES``), and the analytic backend beside every installed ``qp:*`` solver (``cvxpy:*`` only when asked: it
is slow). ``None`` in a field means "all available here". ``benchmarks/README.md`` points here.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..laws import LAW_NAMES


@dataclass(frozen=True)
class Suite:
    """A named selection for the benchmark grid (``None``: everything available on this install).

    ``perturbations``: per law and backend, the runs' perturbations (dicts of ``delay``, ``noise``,
    ``model_error``; ``{}`` the plain run; :mod:`safetyfilter.harness.perturbations`), or ``None`` for plain runs only;
    ``episodes``: seeded episodes per cell (:mod:`safetyfilter.harness.episodes`), or ``None`` for one plain run;
    ``durations``: simulated seconds per scenario (``duration`` applies to the others; ``--duration`` wins
    over both).

    Attributes
    ----------
    description : str
        One line for ``safetyfilter list`` and the report header.
    scenarios : tuple or None
        Registered scenario names (``None``: every registered one whose dependencies are installed).
    laws : tuple
        Law names (default: every law, ``safetyfilter.laws.LAW_NAMES``).
    backends : tuple or None
        Backend names (``None``: ``analytic`` and every installed ``qp:*`` solver).
    duration : float or None
        Simulated seconds per run (``None``: each scenario's own).
    perturbations : tuple or None
        Per law and backend, the runs' perturbations (dicts of ``delay``, ``noise``, ``model_error``; ``{}`` the
        plain run), or ``None`` for plain runs only.
    episodes : int or None
        Seeded episodes per cell, or ``None`` for one plain run.
    durations : dict or None
        Simulated seconds per scenario name, over ``duration``.
    exclude : tuple
        Scenario names left out when ``scenarios`` is ``None`` (named on the command line, they run).
    """

    description: str
    scenarios: tuple[str, ...] | None = None
    laws: tuple[str, ...] = LAW_NAMES
    backends: tuple[str, ...] | None = None
    duration: float | None = None
    perturbations: tuple[dict, ...] | None = None
    episodes: int | None = None
    durations: dict[str, float] | None = None
    exclude: tuple[str, ...] = ()


FAMILY_LAWS = ("conventional", "reduced", "discrete", "ecbf", "dcbf")
"""The laws the ``families`` suite compares: invariance control (the seed's conventional (13), the chattering
reduction, its discrete variant) and the control barrier functions (exponential and discrete-time)."""

FAMILY_NOISE = 1e-3
"""The ``families`` suite's measurement noise: 1 mm on positions, 1 mrad on orientation (and on the Panda's joint
angles), 10 mm/s and 10 mrad/s on velocities (:data:`~safetyfilter.harness.perturbations.NOISE_SCALE`)."""

FAMILY_PERTURBATIONS = ({}, {"delay": 2}, {"noise": FAMILY_NOISE}, {"model_error": 0.2})
"""The ``families`` suite's perturbations: none, the command 2 steps (2 ms) late, 1 mm noise, the robot's masses,
inertias and damping 20 % above the controller's."""

FAMILY_EPISODES = 20
"""Episodes per cell of the ``families`` suite: the 95 % intervals of the laws' chattering and overshoot separate
where the laws differ (most clearly paired by episode: every law runs the same seeds). The 800 runs took 476 s
with ``--jobs 2`` on a shared, busy 2-core machine (9 CPU minutes: about 4.5 minutes on two free cores); pass
``--episodes`` for fewer."""

WHOLE_ARM = ("panda-clutter", "panda-hand")
"""The whole-arm scenarios: left out of the ``default`` suite (170 and 412 rows on the numpy engine: a 4 s run takes
5 to 10 s, every law and backend of the grid minutes) and out of ``families`` (its 20 episodes x 4 perturbations per
cell would be 80 such runs per law); the ``whole-arm`` suite runs them."""

SUITES: dict[str, Suite] = {
    "default": Suite("every registered scenario but the whole-arm ones (suite whole-arm) x every law x analytic "
                     "and every installed qp:* solver", exclude=WHOLE_ARM),
    "laws": Suite("the seed's scenarios x every law, analytic backend", ("paper-sim", "paper-exp", "corner"),
                  backends=("analytic",)),
    "quick": Suite("a smoke run, 1 s simulated: paper-sim and corner, conventional and reduced, analytic and daqp",
                   ("paper-sim", "corner"), ("conventional", "reduced"), ("analytic", "qp:daqp"), duration=1.0),
    "families": Suite("which law under which perturbation: paper-exp and panda-box x conventional, reduced, "
                      "discrete, ecbf, dcbf x none, delay 2, noise 1 mm, model error 20 %, qp:daqp, "
                      f"{FAMILY_EPISODES} episodes per cell", ("paper-exp", "panda-box"), FAMILY_LAWS,
                      ("qp:daqp",), perturbations=FAMILY_PERTURBATIONS, episodes=FAMILY_EPISODES,
                      durations={"paper-exp": 6.0, "panda-box": 5.0}),
    "whole-arm": Suite("the whole arm among obstacles: panda-clutter and panda-hand x every law, qp:daqp",
                       WHOLE_ARM, backends=("qp:daqp",)),
}
