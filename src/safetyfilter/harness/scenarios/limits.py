"""Scenarios at the limits of the closed form (14): more active rows than inputs, and input bounds."""

from __future__ import annotations

import numpy as np

from ...constraints import CartesianBox, ConstraintSet, HalfSpace
from ...systems import CartesianState, CartesianSystem
from ..control import FixedPose, Push, Pushes
from .base import Scenario
from .paper import EXPERIMENT_BOX, TABLE_I, _common_params, admittance, plant
from .registry import register

APEX = (0.70, 0.265, -0.425)
"""The pyramid's apex: the experiment box's x_max face, centred in y and z."""

HALF_ANGLE_DEG = 30.0
"""Each face of the pyramid makes this angle with the x axis (a 60 deg opening, as a narrow tool holder)."""


def pyramid(apex=APEX, half_angle_deg: float = HALF_ANGLE_DEG, gamma: float = TABLE_I["gamma_cart"]) -> HalfSpace:
    """Four planes through ``apex`` with normals ``(cos a, +-sin a, 0)`` and ``(cos a, 0, +-sin a)``: the region
    inside is a square pyramid opening towards ``-x``; near its apex all four rows are active at once.

    Parameters
    ----------
    apex
        (3,) the apex (m), default :data:`APEX`.
    half_angle_deg
        The angle of each face to the x axis (deg), default :data:`HALF_ANGLE_DEG`.
    gamma
        The rows' braking (< 0), default Table I's Cartesian -18.

    Returns
    -------
    safetyfilter.constraints.HalfSpace
        The four rows ``pyramid``.
    """
    a = np.deg2rad(half_angle_deg)
    c, s = np.cos(a), np.sin(a)
    normals = np.array([[c, s, 0.0], [c, -s, 0.0], [c, 0.0, s], [c, 0.0, -s]])
    return HalfSpace(normals, normals @ np.asarray(apex, dtype=float), gamma=gamma, name="pyramid")


@register("overconstrained")
def overconstrained(duration: float = 3.0, force: float = 100.0, plant_kind: str = "pd") -> Scenario:
    """A person pushes the end effector into the apex of a pyramid: four rows active, three translational inputs.

    Not in the seed: the seed's closed form (14) assumes at most ``dim u`` active rows of full rank. Here the
    four faces' gradients all lie in the translational input space (rank 3), so near the apex (14) has no
    solution: the analytic backend reports ``overconstrained`` (least squares, rows violated), while a QP
    backend holds every row. Chosen here:

    - constraints: :func:`pyramid`, apex (0.70, 0.265, -0.425) m (the experiment box's x_max face, centred),
      faces at 30 deg to the x axis, ``gamma`` = -18 (Table I's Cartesian value);
    - admittance and tracking robot: as ``paper-exp`` (Table I, ``M_p`` = 10 kg, ``M_o`` = 1/3 kg m^2, PD robot);
    - start and reference: 8 cm before the apex on its axis, at rest, identity orientation;
    - human wrench: ``force`` = 100 N along (1, 0.06, -0.04) (normalized: nearly along the axis, so that the four
      faces activate within a few steps of each other on the way in; slightly off it, so that their targets
      are inconsistent), ramp 0.2 s from t = 0.2 s, hold 1.8 s, release 0.4 s. The spring alone would let it
      settle 9 cm beyond the apex; the pose rests in the apex with four rows active for about 1.7 s.

    Parameters
    ----------
    duration
        Simulated seconds.
    force
        The push (N).
    plant_kind
        The tracking robot: ``"pd"``, ``"perfect"`` or ``"stiff"``.

    Returns
    -------
    safetyfilter.harness.scenarios.Scenario
        The scenario, ready for :func:`~safetyfilter.harness.simulate`.

    Raises
    ------
    ValueError
        For an unknown ``plant_kind`` or a ``duration`` shorter than a step.
    """
    dt = TABLE_I["T_A"]
    start = (APEX[0] - 0.08, APEX[1], APEX[2])
    d = np.array([1.0, 0.06, -0.04])
    f = force * d / np.linalg.norm(d)
    ref = FixedPose(start)
    wrench = Pushes([Push(0.2, 0.2, 1.8, 0.4, (*f.tolist(), 0.0, 0.0, 0.0))])
    return Scenario(
        name="overconstrained", description="push into a pyramid's apex: four rows active, three translational inputs",
        dt=dt, duration=duration, system=CartesianSystem(dt), constraints=ConstraintSet([pyramid()]),
        initial_state=CartesianState(start), nominal=admittance(ref), reference=ref, wrench=wrench,
        plant=plant(plant_kind, dt), doc=overconstrained.__doc__,
        params={**_common_params(), "plant": plant_kind, "force_N": force, "apex": APEX,
                "half_angle_deg": HALF_ANGLE_DEG})


SATURATION_LIMIT = 4.0
"""m/s^2 and rad/s^2: the acceleration the desired trajectory may have (the robot's), below ``|gamma|`` = 18."""

SLACK_PENALTY = 1e6
"""Slack weight given to QP backends built by name: an infeasible step returns the least-violating command."""


@register("saturation")
def saturation(duration: float = 1.5, force: float = 80.0, limit: float = SATURATION_LIMIT,
               plant_kind: str = "pd") -> Scenario:
    """A fast push against the box face x_max with input bounds too tight to brake in time.

    Not in the seed. The rows count on braking at ``|gamma|`` = 18 m/s^2 (Table I), but the desired trajectory
    may only accelerate at ``limit`` = 4 m/s^2 per axis (an input bound ``|u_i| <= 4``, passed to backends
    built by name, and the bound the applied command is clipped to). Once the row activates, braking in time is
    infeasible: a QP backend with slack (``slack_penalty`` = 1e6, passed to backends built by name) returns the
    least-violating command (full braking) with status ``relaxed`` and the slack; without slack a QP falls
    back. The analytic backend cannot see the bound: its command is clipped on application. Either way the
    desired pose penetrates, by about ``v^2 / 2 (1/limit - 1/|gamma|)``: measured and reported, not hidden.
    The filter's construction-time braking check would refuse these rows (``gamma`` = -18 beyond the -4 the
    bounds deliver): the scenario sets ``check_braking=False`` on purpose, since showing that failure is its
    point; a real set-up would give the rows ``gamma >= -limit``.
    Chosen here:

    - constraints: the experiment's box (seed section VI) without the cone, ``gamma`` = -18;
    - admittance and tracking robot: as ``paper-exp`` (Table I, ``M_p`` = 10 kg, ``M_o`` = 1/3 kg m^2, PD robot);
    - start and reference: (0.60, 0.265, -0.425) m, 10 cm before x_max, at rest;
    - human wrench: ``force`` = 80 N along +x, ramp 0.1 s from t = 0.1 s, hold 0.6 s, release 0.3 s: the pose
      reaches x_max at about 0.54 m/s (and, once braked, can be held at the face: against the spring the push
      leaves 2 m/s^2 to cancel); 1.5 s.

    Parameters
    ----------
    duration
        Simulated seconds.
    force
        The push along +x (N).
    limit
        The input bound per axis (m/s^2 and rad/s^2), default :data:`SATURATION_LIMIT`.
    plant_kind
        The tracking robot: ``"pd"``, ``"perfect"`` or ``"stiff"``.

    Returns
    -------
    safetyfilter.harness.scenarios.Scenario
        The scenario, ready for :func:`~safetyfilter.harness.simulate`.

    Raises
    ------
    ValueError
        For an unknown ``plant_kind`` or a ``duration`` shorter than a step.
    """
    dt = TABLE_I["T_A"]
    start = (0.60, 0.265, -0.425)
    ref = FixedPose(start)
    wrench = Pushes([Push(0.1, 0.1, 0.6, 0.3, (force, 0.0, 0.0, 0.0, 0.0, 0.0))])
    box = CartesianBox(EXPERIMENT_BOX["lower"], EXPERIMENT_BOX["upper"], gamma=TABLE_I["gamma_cart"], name="box")
    bounds = (np.full(6, -limit), np.full(6, limit))
    return Scenario(
        name="saturation", description="fast push with input bounds too tight to brake in time: the QP relaxes",
        dt=dt, duration=duration, system=CartesianSystem(dt), constraints=ConstraintSet([box]),
        initial_state=CartesianState(start), nominal=admittance(ref), reference=ref, wrench=wrench,
        plant=plant(plant_kind, dt), input_bounds=bounds, backend_options={"slack_penalty": SLACK_PENALTY},
        check_braking=False, doc=saturation.__doc__,
        params={**_common_params(), "plant": plant_kind, "force_N": force, "limit": limit})
