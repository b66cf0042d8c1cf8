"""The seed's simulation (section V, Table I, Figs. 4-9) and experiment (section VI, Figs. 11-14)."""

from __future__ import annotations

import numpy as np

from ...constraints import CartesianBox, ConstraintSet, OrientationCone
from ...errors import ConfigurationError
from ...systems import CartesianState, CartesianSystem
from ..control import (
    CartesianAdmittance,
    FixedPose,
    PDDoubleIntegrator,
    PerfectTracking,
    PoseTrajectory,
    Push,
    Pushes,
    RandomPushes,
    Reference,
    smoothstep,
)
from .base import Scenario
from .registry import register

TABLE_I = {"T_A": 1e-3, "K_p": 600.0, "K_o": 20.0, "D_p": 80.0, "D_o": 7.0, "x_min": 0.57, "x_max": 0.70,
           "alpha_max_deg": 9.0, "gamma_cart": -18.0, "gamma_rot": -12.0}
"""The seed's Table I (its ``K_p`` unit "N/s" is a typo for N/m)."""

M_P = 10.0
"""Translational admittance inertia (kg); the seed gives none. 10 kg is a light object to move by hand; with
Table I it gives a natural frequency of 7.7 rad/s (1.2 Hz) and a damping ratio of 0.52: the response overshoots
a little, as the seed's figures do."""

M_O = M_P * TABLE_I["K_o"] / TABLE_I["K_p"]
"""Rotational admittance inertia (kg m^2); the seed gives none. ``M_o = M_p K_o / K_p = 1/3`` gives rotation
the same natural frequency as translation (7.7 rad/s), so twisting and pushing respond on one time scale (a
radius of gyration of 0.18 m); with ``D_o`` = 7 the rotation is overdamped (damping ratio 1.36)."""

EXPERIMENT_BOX = {"lower": (0.57, 0.13, -0.50), "upper": (0.70, 0.40, -0.35)}
"""The experiment's box (section VI-A)."""

PLANTS = ("pd", "perfect", "stiff")


def admittance(reference: Reference) -> CartesianAdmittance:
    """The nominal of every seed scenario: (15)-(16) with Table I and the chosen inertias.

    Parameters
    ----------
    reference
        The pose the admittance's spring pulls towards.

    Returns
    -------
    safetyfilter.harness.CartesianAdmittance
        ``K_p``, ``D_p``, ``K_o``, ``D_o`` of Table I, inertias :data:`M_P` and :data:`M_O`.
    """
    return CartesianAdmittance(reference, stiffness=TABLE_I["K_p"], damping=TABLE_I["D_p"], inertia=M_P,
                               rotational_stiffness=TABLE_I["K_o"], rotational_damping=TABLE_I["D_o"],
                               rotational_inertia=M_O)


def cone() -> OrientationCone:
    """Seed (18), (25): the end effector's y axis within 9 deg of the robot's y axis.

    Returns
    -------
    safetyfilter.constraints.OrientationCone
        The row ``cone`` with Table I's ``alpha_max`` and ``gamma`` (-12).
    """
    return OrientationCone(axis=[0, 1, 0], reference=[0, 1, 0], max_angle=np.deg2rad(TABLE_I["alpha_max_deg"]),
                           gamma=TABLE_I["gamma_rot"], name="cone")


def experiment_constraints() -> ConstraintSet:
    """The experiment's box (Table I's x bounds plus y and z) and the 9 deg cone.

    Returns
    -------
    safetyfilter.ConstraintSet
        The box ``box`` (``gamma`` -18, bounds :data:`EXPERIMENT_BOX`) and :func:`cone`.
    """
    box = CartesianBox(EXPERIMENT_BOX["lower"], EXPERIMENT_BOX["upper"], gamma=TABLE_I["gamma_cart"], name="box")
    return ConstraintSet([box, cone()])


def plant(kind: str, dt: float):
    """The tracking robot: ``"pd"`` (the seed's PD-controlled damped double integrator), ``"perfect"``, or
    ``"stiff"`` (:class:`~safetyfilter.harness.tracking.StiffCartesianPlant`: position-controlled, it leaves the desired
    pose only while its actuators saturate, as the seed's robot in section VI).

    Parameters
    ----------
    kind
        ``"pd"``, ``"perfect"`` or ``"stiff"``.
    dt
        The control period (s).

    Returns
    -------
    safetyfilter.harness.Plant
        A new tracking robot with its defaults.

    Raises
    ------
    ValueError
        For an unknown ``kind``, listing the choices.
    """
    if kind == "pd":
        return PDDoubleIntegrator(dt)
    if kind == "perfect":
        return PerfectTracking()
    if kind == "stiff":
        from ..tracking import StiffCartesianPlant

        return StiffCartesianPlant(dt)
    raise ConfigurationError(f"plant must be one of {PLANTS}, got {kind!r}")


def _common_params() -> dict:
    return {"M_p": M_P, "M_o": round(M_O, 6), "table_I": dict(TABLE_I)}


# --- paper-sim ---------------------------------------------------------------------------------------------

SIM_START = (0.635, 0.25, -0.42)
SIM_TWIST = 3.5  # N m


def _sim_position(t: np.ndarray) -> np.ndarray:
    x = (SIM_START[0] + 0.115 * smoothstep(t, 0.3, 1.1) - 0.23 * smoothstep(t, 2.9, 3.7)
         + 0.115 * smoothstep(t, 5.0, 5.6))
    y = SIM_START[1] + 0.08 * np.sin(2.0 * np.pi * t / 4.0)
    return np.stack([x, y, np.full_like(t, SIM_START[2])], axis=1)


@register("paper-sim")
def paper_sim(duration: float = 6.0, plant_kind: str = "pd") -> Scenario:
    """The seed's simulation (section V, Table I, Figs. 4-9): x bounds and the 9 deg cone about the y axis.

    Exactly Table I: ``T_A`` = 1 ms, ``K_p`` = 600 N/m, ``K_o`` = 20 N m/rad, ``D_p`` = 80 N s/m, ``D_o`` = 7 N m s/rad,
    ``x`` in [0.57, 0.70] m, ``alpha_max`` = 9 deg between the end effector's and the robot's y axes, ``gamma`` =
    -18 (box rows) and -12 (cone). Only x is bounded, as in the seed's simulation.

    Chosen here (the seed gives none of it):

    - inertias ``M_p`` = 10 kg, ``M_o`` = 1/3 kg m^2 (:data:`M_P`, :data:`M_O`);
    - reference: starts at (0.635, 0.25, -0.42) m, identity orientation; x moves (minimum jerk) to 0.75 m
      (5 cm beyond ``x_max``) over 0.3-1.1 s, to 0.52 m (5 cm beyond ``x_min``) over 2.9-3.7 s and back to 0.635 m
      over 5.0-5.6 s; y swings as 0.25 + 0.08 sin(2 pi t / 4) m, so the pose slides along each x boundary for
      about 2 s (the spring pushes 30 N into it, a nominal 3 m/s^2);
    - human wrench: a twist of 3.5 N m about z (0.8-4.3 s, 0.5 s ramp up, 1 s ramp down) overlapped by one about x
      (2.3-5.3 s, 1 s ramp up, 0.5 s ramp down): 3.5 N m alone would hold the angle at 10 deg, so the y axis is
      pressed against the 9 deg cone, with a nominal pseudo input of about 1 rad/s^2 as in Fig. 8, and slides
      along it as the twist turns from z to x, for about 3 s;
    - tracking robot: the PD-controlled damped double integrator of :class:`~safetyfilter.harness.PDDoubleIntegrator`
      (defaults), or ``plant_kind="perfect"``;
    - law parameters: the library defaults (``n`` = 10, ``g`` = 0.5, ``gamma_min`` = -200; see docs/scenarios.md
      for their sensitivity).

    Parameters
    ----------
    duration
        Simulated seconds.
    plant_kind
        The tracking robot: ``"pd"``, ``"perfect"`` or ``"stiff"`` (:func:`plant`).

    Returns
    -------
    safetyfilter.harness.scenarios.Scenario
        The scenario, ready for :func:`~safetyfilter.harness.simulate`.

    Raises
    ------
    ValueError
        For an unknown ``plant_kind`` (choices ``"pd"``, ``"perfect"``, ``"stiff"``) or a ``duration`` shorter
        than one step.
    """
    dt = TABLE_I["T_A"]
    box = CartesianBox([TABLE_I["x_min"], -np.inf, -np.inf], [TABLE_I["x_max"], np.inf, np.inf],
                       gamma=TABLE_I["gamma_cart"], name="box")
    ref = PoseTrajectory(_sim_position)
    tw = SIM_TWIST
    wrench = Pushes([Push(0.8, 0.5, 2.0, 1.0, (0, 0, 0, 0, 0, tw)), Push(2.3, 1.0, 1.5, 0.5, (0, 0, 0, tw, 0, 0))])
    return Scenario(
        name="paper-sim", description="seed sec. V: x bounds and 9 deg cone, Table I, slides along both",
        dt=dt, duration=duration, system=CartesianSystem(dt), constraints=ConstraintSet([box, cone()]),
        initial_state=CartesianState(SIM_START), nominal=admittance(ref), reference=ref, wrench=wrench,
        plant=plant(plant_kind, dt), doc=paper_sim.__doc__,
        params={**_common_params(), "plant": plant_kind, "twist_Nm": tw})


# --- paper-exp ---------------------------------------------------------------------------------------------

EXP_CENTER = (0.635, 0.265, -0.425)


@register("paper-exp")
def paper_exp(duration: float = 6.0, seed: int = 0, max_force: float = 80.0, max_torque: float = 6.0,
              plant_kind: str = "pd") -> Scenario:
    """The seed's experiment (section VI, Figs. 11-14): box and cone under random human forces and torques.

    From the seed: Table I, and the box ``x`` in [0.57, 0.70], ``y`` in [0.13, 0.40], ``z`` in [-0.50, -0.35] m with
    the 9 deg cone about the y axis; "forces and torques of random direction and magnitude are applied"; without
    force the pose returns to the reference, without torque the y axis realigns (Figs. 11, 13).

    Chosen here:

    - reference: fixed at the box centre (0.635, 0.265, -0.425) m, identity orientation; the run starts there;
    - human wrench: :class:`~safetyfilter.harness.RandomPushes` with ``seed``: pushes up to ``max_force`` = 80 N
      (the spring needs 39-81 N to hold the pose at a face) and twists up to ``max_torque`` = 6 N m (3.1 N m holds
      the y axis at 9 deg), directions uniform on the sphere, magnitudes uniform in [0.25, 1] of the maximum,
      ramps 0.15-0.4 s, holds 0.1-0.8 s, gaps -0.2-0.5 s: smooth and irregular like a hand. With ``seed`` = 0 the
      pose meets ``x_min``, ``z_min`` and the cone in 6 s;
    - inertias ``M_p`` = 10 kg, ``M_o`` = 1/3 kg m^2, the PD tracking robot (or ``plant_kind="perfect"``, or
      ``"stiff"``: the seed's kind of robot, leaving the desired pose only under saturation, see docs/families.md)
      and the law parameters (library defaults), as ``paper-sim``.

    Parameters
    ----------
    duration
        Simulated seconds.
    seed
        Seed of the random pushes.
    max_force, max_torque
        The largest push (N) and twist (N m).
    plant_kind
        The tracking robot: ``"pd"``, ``"perfect"`` or ``"stiff"`` (:func:`plant`).

    Returns
    -------
    safetyfilter.harness.scenarios.Scenario
        The scenario, ready for :func:`~safetyfilter.harness.simulate`.

    Raises
    ------
    ValueError
        For an unknown ``plant_kind``, a non-positive ``duration`` or one shorter than a step, or a negative
        ``max_force`` or ``max_torque``.
    """
    dt = TABLE_I["T_A"]
    ref = FixedPose(EXP_CENTER)
    wrench = RandomPushes(seed, duration, max_force, max_torque)
    return Scenario(
        name="paper-exp", description="seed sec. VI: box and cone under seeded random human pushes and twists",
        dt=dt, duration=duration, system=CartesianSystem(dt), constraints=experiment_constraints(),
        initial_state=CartesianState(EXP_CENTER), nominal=admittance(ref), reference=ref, wrench=wrench,
        plant=plant(plant_kind, dt), seed=seed, doc=paper_exp.__doc__,
        params={**_common_params(), "plant": plant_kind, "max_force_N": max_force, "max_torque_Nm": max_torque})
