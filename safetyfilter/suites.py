"""Benchmark suites: which scenarios, laws and backends ``safetyfilter bench`` runs.

The CLI's default is :data:`SUITES["default"]`: every registered scenario, the four laws, and the analytic
backend beside every installed ``qp:*`` solver (``cvxpy:*`` only when asked: it is slow). ``None`` in a field
means "all available here". ``benchmarks/README.md`` points here.
"""

from __future__ import annotations

from dataclasses import dataclass

from .laws import LAW_NAMES


@dataclass(frozen=True)
class Suite:
    """A named selection for the benchmark grid (``None``: everything available on this install).

    ``perturbations``: per law and backend, the runs' perturbations (dicts of ``delay``, ``noise``,
    ``model_error``; ``{}`` the plain run; :mod:`safetyfilter.perturbations`), or ``None`` for plain runs only;
    ``episodes``: seeded episodes per cell (:mod:`safetyfilter.episodes`), or ``None`` for one plain run;
    ``durations``: simulated seconds per scenario (``duration`` applies to the others; ``--duration`` wins
    over both).
    """

    description: str
    scenarios: tuple[str, ...] | None = None
    laws: tuple[str, ...] = LAW_NAMES
    backends: tuple[str, ...] | None = None
    duration: float | None = None
    perturbations: tuple[dict, ...] | None = None
    episodes: int | None = None
    durations: dict[str, float] | None = None


SUITES: dict[str, Suite] = {
    "default": Suite("every registered scenario x the four laws x analytic and every installed qp:* solver"),
    "laws": Suite("the seed's scenarios x the four laws, analytic backend", ("paper-sim", "paper-exp", "corner"),
                  backends=("analytic",)),
    "quick": Suite("a one-second smoke run: paper-sim and corner, conventional and reduced, analytic and daqp",
                   ("paper-sim", "corner"), ("conventional", "reduced"), ("analytic", "qp:daqp"), duration=1.0),
}
