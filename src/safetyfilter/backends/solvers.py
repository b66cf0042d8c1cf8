"""The QP solvers a :class:`~safetyfilter.QPBackend` can use: how each is reached, what brings it, its settings.

Every solver is run with settings that make it *accurate*, not fast at any price: a safety filter must meet
its rows, and every step is checked against them anyway (1e-6). Defaults that are not accurate enough here:

- OSQP stops at ``eps_abs = 1e-3`` and violates rows by up to 1e-3..1e-2: tight ``eps``, polishing on;
- HiGHS regularizes QPs by ``qp_regularization_value = 1e-7``, which moves the solution by about 3e-7: off;
- Clarabel, PIQP, SCS and ProxQP stop at 1e-8..1e-4 (ProxQP without the duality-gap check): tightened (Clarabel's
  feasibility tolerance to 1e-10, not 1e-12: below what its regularized KKT solves reach, it stalls).

The table is the single source of truth for the registry, the README and the benchmark header.
"""

from __future__ import annotations

import importlib
import importlib.util
import numbers
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigurationError, SolverNotInstalledError

FAMILIES = ("qp", "cvxpy")
"""Name prefixes: ``qp:<solver>`` (native persistent adapters; qpsolvers for quadprog and SCS), ``cvxpy:<solver>``."""


@dataclass(frozen=True)
class SolverSpec:
    """One solver as a backend reaches it.

    ``adapter``: ``daqp``, ``proxqp``, ``osqp``, ``clarabel``, ``piqp``, ``highs`` (each solver's native persistent
    API, one module ``<adapter>_adapter.py`` each), ``qpsolvers`` (a new problem per call: solvers without a usable
    persistent API) or ``cvxpy``; ``ident``: the name
    the adapter's library uses; ``modules``: what must import; ``pip``/``extra``: what installs it (``extra`` is
    the safetyfilter extra, ``None`` for a base dependency); ``sparse``: the solver takes only sparse matrices;
    ``settings``: passed to the solver as they are; ``soft_settings``: overrides for the slack problem, whose
    multipliers are ``slack_penalty`` times the slack (1e6..1e8): absolute tolerances of 1e-9 are below
    round-off there, so the solvers that stop on them get relative ones; ``note``: why these settings.

    Parameters
    ----------
    name : str
        The solver's name within its family (``"daqp"``, ``"osqp"``, ...).
    family : str
        The backend family that runs it (a key of ``SOLVERS``).
    adapter : str
        The adapter that drives it (see above).
    ident : str
        The name the adapter's library uses for the solver.
    modules : tuple of str
        The Python modules that must import.
    pip : str
        The pip package that installs it.
    extra : str or None
        The safetyfilter extra that installs it; ``None`` for a base dependency.
    settings : dict
        Passed to the solver as they are.
    soft_settings : dict
        Overrides of ``settings`` for the slack problem.
    sparse : bool
        Whether the solver takes only sparse matrices.
    note : str
        Why these settings.
    first_order : bool
        Whether the solver is a first-order method (ADMM: OSQP, SCS). The strict priority outside the set does
        not run its second stage on such a solver (:class:`~safetyfilter.QPBackend`): that stage's feasible set
        is a sliver 1e-7 wide, where ADMM stalls (OSQP: 100-300 ms to its iteration limit on the Panda's
        recovering steps, then no solution) - the first stage's command is kept, as when the stage fails.
    """

    name: str
    family: str
    adapter: str
    ident: str
    modules: tuple[str, ...]
    pip: str
    extra: str | None
    settings: dict = field(default_factory=dict)
    soft_settings: dict = field(default_factory=dict)
    sparse: bool = False
    note: str = ""
    first_order: bool = False

    @property
    def label(self) -> str:
        """``"family:name"``, as the backends and the command line name the solver."""
        return f"{self.family}:{self.name}"

    @property
    def install_hint(self) -> str:
        """The pip command that installs the solver (the one its error message suggests)."""
        if self.extra is None:
            return f"pip install {self.pip} (a base dependency of safetyfilter: reinstall it)"
        return f"pip install 'safetyfilter[{self.extra}]'"

    def installed(self) -> bool:
        """Whether every module it needs can be found (without importing them: cheap).

        Returns
        -------
        bool
        """
        for mod in self.modules:
            try:
                if importlib.util.find_spec(mod) is None:
                    return False
            except (ImportError, ValueError):  # ValueError: a module set to None in sys.modules (a mocked import)
                return False
        return True

    def require(self) -> None:
        """Import what the solver needs, or raise :class:`~safetyfilter.SolverNotInstalledError` (an
        ImportError) naming the extra that brings it.

        Raises
        ------
        safetyfilter.SolverNotInstalledError
            A module the solver needs does not import; the message names the package and the install command.
        """
        for mod in self.modules:
            try:
                importlib.import_module(mod)
            except ImportError as exc:
                raise SolverNotInstalledError(f"solver {self.label!r} needs the Python package {mod!r}, which is not "
                                              f"installed here: {self.install_hint}") from exc

    def check_settings(self, settings) -> None:
        """Refuse a setting the solver does not have (it would be ignored, or fail every step).

        Parameters
        ----------
        settings : dict
            the user's settings (names to values).

        Raises
        ------
        ConfigurationError
            naming the unknown settings and the valid ones (read from the solver's own settings object).
        """
        unknown = [key for key in settings if not _has_setting(self.name, key)]
        if unknown:
            valid = known_settings(self.name)
            listed = ", ".join(sorted(valid)) if valid is not None else "see the solver's documentation"
            raise ConfigurationError(f"settings: solver {self.label!r} has no setting "
                                     f"{', '.join(map(repr, unknown))}; valid settings: {listed or 'none'}")
        defaults = _setting_defaults(self.name)
        for key, value in settings.items():
            want = _setting_kind(defaults.get(key)) if defaults else None
            if want is not None and not _is_kind(value, want):
                raise ConfigurationError(f"settings: {key!r} of solver {self.label!r} must be {want} (as its "
                                         f"default {defaults[key]!r}), got {value!r}")


# SCS has no settings object to read them from: its documented settings (scs 3.x)
_SCS_SETTINGS = frozenset({
    "normalize", "scale", "adaptive_scale", "rho_x", "max_iters", "eps_abs", "eps_rel", "eps_infeas", "alpha",
    "time_limit_secs", "verbose", "warm_start", "acceleration_lookback", "acceleration_interval",
    "write_data_filename", "log_csv_filename"})


def known_settings(solver: str) -> frozenset[str] | None:
    """The setting names of ``solver`` (a solver name, e.g. ``"daqp"``), read from its own settings object;
    ``None`` for HiGHS (whose options are checked one by one, :meth:`SolverSpec.check_settings`)."""
    if solver == "daqp":
        import daqp

        return frozenset(daqp.Model().settings)
    if solver == "proxqp":
        from proxsuite import proxqp

        return _attributes(proxqp.Settings())
    if solver == "osqp":
        from osqp import ext_builtin

        return _attributes(ext_builtin.OSQPSettings())
    if solver == "clarabel":
        import clarabel

        return _attributes(clarabel.DefaultSettings())
    if solver == "piqp":
        import piqp

        return _attributes(piqp.DenseSolver().settings)
    if solver == "scs":
        return _SCS_SETTINGS
    if solver == "quadprog":
        return frozenset()  # quadprog has no settings
    return None


def _setting_defaults(solver: str) -> dict | None:
    """The default value of each setting of ``solver``, read from its own settings object (None where there is
    none to read: HiGHS, SCS)."""
    if solver == "daqp":
        import daqp

        return dict(daqp.Model().settings)
    if solver == "proxqp":
        from proxsuite import proxqp

        obj = proxqp.Settings()
    elif solver == "osqp":
        from osqp import ext_builtin

        obj = ext_builtin.OSQPSettings()
    elif solver == "clarabel":
        import clarabel

        obj = clarabel.DefaultSettings()
    elif solver == "piqp":
        import piqp

        obj = piqp.DenseSolver().settings
    else:
        return None
    return {a: getattr(obj, a) for a in _attributes(obj)}


def _setting_kind(default) -> str | None:
    """What a setting with this default takes: "True or False", "an integer", "a real number", "a string", or
    None (another type, e.g. an enum: left to the solver)."""
    if isinstance(default, bool):
        return "True or False"
    if isinstance(default, numbers.Integral):
        return "an integer"
    if isinstance(default, numbers.Real):
        return "a real number"
    if isinstance(default, str):
        return "a string"
    return None


def _is_kind(value, kind: str) -> bool:
    if kind == "True or False":  # a bool setting also takes 0 / 1 (as the C solvers' int flags do)
        return isinstance(value, (bool, np.bool_)) or (isinstance(value, numbers.Integral) and value in (0, 1))
    if kind == "an integer":  # an int flag (OSQP's polishing) takes True / False
        return isinstance(value, (numbers.Integral, np.bool_))
    if kind == "a real number":
        return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
    return isinstance(value, str)


def _attributes(obj) -> frozenset[str]:
    return frozenset(a for a in dir(obj) if not a.startswith("_") and not callable(getattr(obj, a)))


def _has_setting(solver: str, key: str) -> bool:
    if solver == "highs":
        import highspy

        return highspy.Highs().getOptionType(key)[0] == highspy.HighsStatus.kOk
    return key in known_settings(solver)


_TIGHT = 1e-9

_QP = (
    SolverSpec("daqp", "qp", "daqp", "daqp", ("daqp",), "daqp", None,
               {"primal_tol": _TIGHT, "eps_prox": 0.0, "iter_limit": 1000},
               note="dual active set, exact on its working set; primal_tol 1e-9 (a row is added when violated "
                    "by more), no proximal term (W is positive definite)"),
    SolverSpec("proxqp", "qp", "proxqp", "proxqp", ("proxsuite",), "proxsuite", None,
               {"eps_abs": _TIGHT, "eps_rel": 0.0, "check_duality_gap": True, "eps_duality_gap_abs": _TIGHT,
                "eps_duality_gap_rel": 0.0, "eps_primal_inf": 1e-4, "max_iter": 1000},
               {"eps_abs": 1e-7, "eps_rel": 1e-12, "eps_duality_gap_rel": 1e-12, "max_iter": 500, "max_iter_in": 50},
               note="augmented Lagrangian; warm start from the previous step, preconditioner updated with the "
                    "rows, duality-gap check on; an infeasible verdict at its default threshold 1e-4 (fast: a few "
                    "iterations) is confirmed by a fresh solver at 1e-8 within 100 iterations (at 1e-4 it calls "
                    "some feasible problems with near-parallel rows infeasible; at 1e-8 alone, detecting a truly "
                    "infeasible step takes ~1e4 iterations, 60 ms); the slack problem (conditioned by the "
                    "penalty) is slow: at most 500 iterations of at most 50 inner ones (a failing one took 410 ms "
                    "with the default 1500 inner iterations, 58 ms now, with the same statuses on saturation and "
                    "panda-box), "
                    "and it often fails (fallback)"),
    SolverSpec("osqp", "qp", "osqp", "osqp", ("osqp",), "osqp", None,
               {"eps_abs": 1e-7, "eps_rel": 0.0, "polishing": True, "polish_refine_iter": 10, "max_iter": 100000},
               {"eps_abs": 1e-6, "eps_rel": 1e-9},
               sparse=True, note="ADMM: its default eps 1e-3 violates rows by ~1e-3. eps 1e-7 and polishing (an "
                                 "exact solve on the identified active set); at 1e-9 it sometimes hits max_iter. The "
                                 "slack problem sometimes fails (fallback)", first_order=True),
    SolverSpec("quadprog", "qp", "qpsolvers", "quadprog", ("qpsolvers", "quadprog"), "quadprog", "gpl", {},
               note="Goldfarb-Idnani dual active set, exact; GPL, hence an optional extra"),
    SolverSpec("clarabel", "qp", "clarabel", "clarabel", ("clarabel",), "clarabel", "solvers",
               {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-10, "tol_ktratio": 1e-10,
                "presolve_enable": False},
               {"tol_ktratio": 1e-8},
               sparse=True, note="interior point: the solution error is about the square root of the gap "
                                 "tolerance, so the gap tolerances are 1e-12; feasibility 1e-10 (at 1e-12, below "
                                 "what its regularized KKT solves reach, it stalls with InsufficientProgress on "
                                 "well-conditioned problems that it solves to 1e-13 at 1e-10); presolve off, as its "
                                 "data updates require (the adapter enforces it)"),
    SolverSpec("piqp", "qp", "piqp", "piqp", ("piqp",), "piqp", "solvers",
               {"eps_abs": 1e-10, "eps_rel": 0.0, "check_duality_gap": True, "eps_duality_gap_abs": 1e-10,
                "eps_duality_gap_rel": 0.0},
               {"eps_abs": 1e-9, "eps_rel": 1e-12, "eps_duality_gap_rel": 1e-12},
               note="proximal interior point, dense backend"),
    SolverSpec("highs", "qp", "highs", "highs", ("highspy",), "highspy", "solvers",
               {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10,
                "qp_regularization_value": 0.0, "qp_iteration_limit": 10000},
               sparse=True, note="active set; its default QP regularization 1e-7 moves the solution by ~3e-7: off; "
                                 "without a limit one recovering step's QP cycled for minutes: 10000 iterations at "
                                 "most (then no solution: the backend's fallback; an iteration limit, not a time "
                                 "limit, so that a step's result does not depend on the machine's load)"),
    SolverSpec("scs", "qp", "qpsolvers", "scs", ("qpsolvers", "scs"), "scs", "cvxpy",
               {"eps_abs": 1e-10, "eps_rel": 0.0, "max_iters": 100000},
               {"eps_rel": 1e-12},
               sparse=True, note="first-order conic (comes with cvxpy); slow to converge this tightly",
               first_order=True),
)

_CVXPY = (
    SolverSpec("clarabel", "cvxpy", "cvxpy", "CLARABEL", ("cvxpy", "clarabel"), "cvxpy", "cvxpy",
               {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12, "tol_ktratio": 1e-10},
               {"tol_feas": 1e-10, "tol_ktratio": 1e-8}),
    SolverSpec("osqp", "cvxpy", "cvxpy", "OSQP", ("cvxpy", "osqp"), "cvxpy", "cvxpy",
               {"eps_abs": _TIGHT, "eps_rel": 0.0, "polishing": True, "polish_refine_iter": 10, "max_iter": 100000},
               {"eps_abs": 1e-6, "eps_rel": 1e-9}, first_order=True),
    SolverSpec("daqp", "cvxpy", "cvxpy", "DAQP", ("cvxpy", "daqp"), "cvxpy", "cvxpy",
               {"primal_tol": _TIGHT}),
    SolverSpec("piqp", "cvxpy", "cvxpy", "PIQP", ("cvxpy", "piqp"), "cvxpy", "cvxpy,solvers",
               {"eps_abs": 1e-10, "eps_rel": 0.0, "check_duality_gap": True, "eps_duality_gap_abs": 1e-10,
                "eps_duality_gap_rel": 0.0},
               {"eps_abs": 1e-9, "eps_rel": 1e-12, "eps_duality_gap_rel": 1e-12}),
    SolverSpec("highs", "cvxpy", "cvxpy", "HIGHS", ("cvxpy", "highspy"), "cvxpy", "cvxpy,solvers",
               {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10,
                "qp_regularization_value": 0.0}),
    SolverSpec("scs", "cvxpy", "cvxpy", "SCS", ("cvxpy", "scs"), "cvxpy", "cvxpy",
               {"eps_abs": 1e-10, "eps_rel": 0.0, "max_iters": 100000}, {"eps_rel": 1e-12}, first_order=True),
)

SOLVERS: dict[str, dict[str, SolverSpec]] = {
    "qp": {s.name: s for s in _QP},
    "cvxpy": {s.name: s for s in _CVXPY},
}
"""``SOLVERS[family][name]``: every solver this package knows how to run accurately."""


def solver_spec(family: str, name: str) -> SolverSpec:
    """The spec of ``family:name``; ConfigurationError (a ValueError) listing the valid choices for an unknown
    name."""
    if family not in SOLVERS:
        raise ConfigurationError(f"unknown solver family {family!r}; choose one of {', '.join(FAMILIES)}")
    table = SOLVERS[family]
    if not isinstance(name, str) or name not in table:
        raise ConfigurationError(f"unknown {family} solver {name!r}; valid choices: {', '.join(table)} "
                         f"(installed here: {', '.join(installed_solvers(family)) or 'none'}; backends are "
                         "analytic, qp:<solver> or cvxpy:<solver>)")
    return table[name]


def installed_solvers(family: str) -> list[str]:
    """Names of the ``family`` solvers whose packages are installed here."""
    return [name for name, spec in SOLVERS[family].items() if spec.installed()]
