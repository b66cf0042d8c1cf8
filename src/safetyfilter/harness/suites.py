"""Benchmark suites: which scenarios, laws and backends ``safetyfilter bench`` runs.

``families`` (docs/families.md) compares the laws under perturbations over seeded episodes.
The CLI's default is :data:`SUITES["default"]`: every registered scenario but :data:`WHOLE_ARM`, every law
(``LAW_NAMES``), and the analytic backend beside every installed ``qp:*`` solver (``cvxpy:*`` only when asked: it
is slow). ``None`` in a field means "all available here". ``benchmarks/README.md`` points here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ConfigurationError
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
    scenario_episodes : dict or None
        Seeded episodes per cell of the named scenarios, over ``episodes`` (``--episodes`` wins over both): e.g.
        fewer for costly scenarios.

    Raises
    ------
    ValueError
        ``episodes`` or a ``scenario_episodes`` value not an integer >= 1, ``scenario_episodes`` without
        ``episodes``, or a ``durations`` value not a finite number > 0.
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
    scenario_episodes: dict[str, int] | None = None

    def __post_init__(self):
        counts = [("episodes", self.episodes)] if self.episodes is not None else []
        counts += [(f"scenario_episodes[{k!r}]", v) for k, v in (self.scenario_episodes or {}).items()]
        for name, value in counts:
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigurationError(f"suite {self.description[:40]!r}...: {name} must be an integer >= 1, "
                                         f"got {value!r}")
        if self.scenario_episodes and self.episodes is None:
            raise ConfigurationError("scenario_episodes needs episodes (the count of the other scenarios)")
        for k, v in (self.durations or {}).items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigurationError(f"durations[{k!r}] must be a finite number > 0 (s), got {v!r}")

    def episodes_for(self, scenario: str) -> int | None:
        """Seeded episodes per cell of ``scenario``: its ``scenario_episodes`` entry, else ``episodes``.

        Parameters
        ----------
        scenario : str
            A scenario name.

        Returns
        -------
        int or None
            ``None`` for one plain run.
        """
        return (self.scenario_episodes or {}).get(scenario, self.episodes)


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
"""Episodes per cell of the ``families`` suite's ``paper-exp`` and ``panda-box``: the 95 % intervals of the laws'
chattering and overshoot separate where the laws differ (most clearly paired by episode: every law runs the same
seeds). The whole-arm scenarios run :data:`WHOLE_ARM_EPISODES`. docs/families.md gives the suite's measured
runtime; pass ``--episodes`` for fewer (it applies to every scenario)."""

WHOLE_ARM = ("panda-clutter", "panda-hand")
"""The whole-arm scenarios: left out of the ``default`` suite (417 and 175 rows: a 4 s run of one law takes a few
CPU seconds, every law and backend of the grid minutes); the ``whole-arm`` suite runs them (every law, 4 s), and
``families`` runs short episodes of them (:data:`WHOLE_ARM_EPISODES` of :data:`WHOLE_ARM_DURATION`)."""

WHOLE_ARM_EPISODES = 2
"""Episodes per cell of the whole-arm scenarios in ``families`` (episode ``i``: seed ``base + i``, new pushes, a
new layout of the balls or a new path of the hand). Two keep the suite's runtime within a quarter more than
without them (docs/families.md); their 95 % intervals (Student t with one degree of freedom) are wide: the
whole-arm rows say whether each perturbation runs and keeps the arm clear, not which law is better."""

WHOLE_ARM_DURATION = 2.0
"""Simulated seconds of each whole-arm episode in ``families``: the random pushes and, on ``panda-clutter``,
the first deliberate push (1.0 to 1.8 s) towards the ball nearest the hand; the hand of ``panda-hand`` starts
moving at 0.3 s."""

FAMILY_SCENARIOS = ("paper-exp", "panda-box", *WHOLE_ARM)
"""The ``families`` suite's scenarios."""

SUITES: dict[str, Suite] = {
    "default": Suite("every registered scenario but the whole-arm ones (suite whole-arm) x every law x analytic "
                     "and every installed qp:* solver", exclude=WHOLE_ARM),
    "laws": Suite("the seed's scenarios x every law, analytic backend", ("paper-sim", "paper-exp", "corner"),
                  backends=("analytic",)),
    "quick": Suite("a smoke run, 1 s simulated: paper-sim and corner, conventional and reduced, analytic and daqp",
                   ("paper-sim", "corner"), ("conventional", "reduced"), ("analytic", "qp:daqp"), duration=1.0),
    "families": Suite("which law under which perturbation: paper-exp, panda-box, panda-clutter and panda-hand x "
                      "conventional, reduced, discrete, ecbf, dcbf x none, delay 2, noise 1 mm, model error 20 %, "
                      f"qp:daqp; {FAMILY_EPISODES} episodes per cell (paper-exp 6 s, panda-box 5 s), the whole-arm "
                      f"ones {WHOLE_ARM_EPISODES} of {WHOLE_ARM_DURATION:g} s", FAMILY_SCENARIOS, FAMILY_LAWS,
                      ("qp:daqp",), perturbations=FAMILY_PERTURBATIONS, episodes=FAMILY_EPISODES,
                      durations={"paper-exp": 6.0, "panda-box": 5.0,
                                 **dict.fromkeys(WHOLE_ARM, WHOLE_ARM_DURATION)},
                      scenario_episodes=dict.fromkeys(WHOLE_ARM, WHOLE_ARM_EPISODES)),
    "whole-arm": Suite("the whole arm among obstacles: panda-clutter and panda-hand x every law, qp:daqp",
                       WHOLE_ARM, backends=("qp:daqp",)),
}
