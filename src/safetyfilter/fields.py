"""The record layout of one filter step, defined once.

:class:`~safetyfilter.FilterResult`, its :meth:`~safetyfilter.FilterResult.copy`, the filter's workspace and
the simulation's recorder (hence :class:`~safetyfilter.harness.Trajectory`) all take their per-step arrays from these
tuples, in this order.
"""

from __future__ import annotations

INPUT_FIELDS: tuple[str, ...] = ("u_nom", "u")
"""Per-input arrays (nu,): the nominal command and the filter's command."""

ROW_FIELDS: tuple[str, ...] = ("h", "hdot", "phi", "z_nom", "zhat", "z_law", "slack")
"""Per-row float arrays (m,): the row value and its rate, the law's ``Phi``, the nominal pseudo input
``z_nom = A u_nom + b``, the law's bound ``zhat`` (``+inf`` on inactive rows), the law's target ``z_law``
(``min(z_nom, zhat)`` on active rows, ``z_nom`` elsewhere) and the relaxation ``slack``."""

ROW_FLAGS: tuple[str, ...] = ("active", "binding")
"""Per-row bool arrays (m,): the law's active set and the rows whose target differs from ``z_nom``."""

STEP_FIELDS: tuple[str, ...] = (*INPUT_FIELDS, *ROW_FIELDS, *ROW_FLAGS)
"""Every array of a :class:`~safetyfilter.FilterResult`, in record order."""
