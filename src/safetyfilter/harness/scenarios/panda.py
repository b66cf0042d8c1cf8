"""The seed's experiment on a 7-DoF arm: the Franka Panda with the box, the cone and its own joint limits.

Importing this module (which registers ``panda-box``) does not load Pinocchio: the factories import the
:class:`~safetyfilter.Manipulator` and the joint-space classes when they build a scenario.
"""

from __future__ import annotations

import functools

import numpy as np

from ...constraints import CartesianBox, ConstraintSet, OrientationCone, joint_limits
from ...errors import ConfigurationError
from ...rotations import from_matrix
from ...systems import panda as _panda
from ..control import FixedPose, PerfectTracking, Push, Pushes, RandomPushes
from .base import Scenario
from .limits import SLACK_PENALTY
from .paper import EXPERIMENT_BOX, TABLE_I, _common_params, admittance
from .registry import register

PLANTS = ("computed-torque", "perfect")

GAMMA_CART = -2.5
"""Braking of the box rows on the Panda (m/s^2), instead of the seed's -18: within what its joint acceleration
limits deliver at every state of the default run (-6.6 m/s^2 at worst; see :func:`panda_box`)."""


@functools.cache
def _ready_tcp() -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The TCP's position and rotation (row-major) at the ready pose, with the robot's base at the origin."""
    from ...systems.manipulator import Manipulator

    p, R = Manipulator.panda().frame_pose(_panda.Q_HOME)
    return tuple(p.tolist()), tuple(R.ravel().tolist())


def ready_pose() -> tuple[np.ndarray, np.ndarray]:
    """``(p_home, R_home)``: the Panda's TCP at the ready pose, base at the origin (about (0.307, 0, 0.487) m,
    ``R = diag(1, -1, -1)``: pointing down).

    Returns
    -------
    tuple of numpy.ndarray
        ``p_home`` (3,) in metres and ``R_home`` (3, 3).

    Raises
    ------
    ImportError
        Without the ``robots`` extra (example-robot-data) or Pinocchio.
    """
    p, R = _ready_tcp()
    return np.array(p), np.array(R).reshape(3, 3)


def _needs_the_panda() -> None:
    _panda.urdf_path()  # ImportError naming the robots extra if example-robot-data is missing


SUMMARY = "seed sec. VI on a Franka Panda: box, cone and joint limits, random pushes"
"""``panda-box``'s one-line description (its ``Scenario.description``): registered with it, so that a listing
does not build the robot."""


@register("panda-box", requires=_needs_the_panda, summary=SUMMARY)
def panda_box(duration: float = 5.0, seed: int = 36, max_force: float = 50.0, max_torque: float = 5.0,
              gamma_cart: float = GAMMA_CART, plant_kind: str = "computed-torque") -> Scenario:
    """The seed's experiment (section VI, Fig. 11) on a 7-DoF Franka Panda (Pinocchio): task rows (box, cone) and
    joint rows (position and velocity limits) in one filter, the seed's stated future work.

    Needs the ``robots`` extra (example-robot-data): ``pip install 'safetyfilter[robots]'``.

    From the seed: the box ``x`` in [0.57, 0.70], ``y`` in [0.13, 0.40], ``z`` in [-0.50, -0.35] m, the 9 deg cone
    (``gamma`` -12), Table I's admittance (``K_p`` 600, ``D_p`` 80, ``K_o`` 20, ``D_o`` 7) with ``M_p`` = 10 kg and
    ``M_o`` = 1/3 kg m^2 as ``paper-exp``, random forces and torques of random direction and magnitude, 1 kHz.

    Chosen here:

    - robot: :meth:`~safetyfilter.Manipulator.panda` (fingers locked, frame ``panda_hand_tcp``), its base at
      ``box_centre - p_home`` = (0.328, 0.265, -0.912) m with the world's axes, so that the TCP of Franka's ready
      pose ``q_home`` is at the box centre (0.635, 0.265, -0.425) m; the run starts there, at rest;
    - cone: the seed bounds the angle between the end effector's y axis and the robot's y axis. The Panda's TCP
      at the ready pose has its y axis along the world's -y (``R_home = diag(1, -1, -1)``, pointing down), so the
      row keeps the TCP's y axis within 9 deg of -y: the same constraint, measured from the start orientation;
    - box braking ``gamma_cart`` = -2.5 m/s^2, not the seed's -18: a row may count only on braking the joint
      acceleration limits deliver. :func:`~safetyfilter.braking_capacity` (the most negative pseudo input
      ``min_u A_i u + b_i`` within the limits, drift and curvature included) over the default run's states
      (reduced, ``qp:daqp``, every 5th of 5000 steps) gives, on the box rows, at best -8.9 (x), -12.7 (y),
      -11.3 (z) m/s^2 and at worst -6.6 (x), -9.7 (y), -9.0 (z): -18 is out of reach at every state, -2.5 within
      it at every state with a margin of 4 m/s^2 left for the other rows sharing the joints (and below the
      3.5-5.6 m/s^2 along x of the analytic backend's minimum-norm correction). The cone (``gamma`` -12 rad/s^2)
      has -48 at best, -27 at the 99th percentile, -11.6 at worst: short of -12 at 1 state of 1000, at 0.45 deg
      from its axis (far inside, the row inactive), where the curvature grows as ``|w|^2 / alpha``; on its axis
      (52 states at rest) no input moves it. Reproduce: ``python docs/panda_report.py braking``. Asked for more
      than the limits deliver, the clipped command brakes less than the law assumes and the bound on penetration
      no longer holds (``gamma_cart=-18`` shows it: 6.8-8.5 times the bound for every law and backend; see
      docs/manipulators.md). These are task rows (``A = G J(q)``), so the filter cannot check them at
      construction; its steps that cannot brake them name them in ``detail``;
    - joint rows: :func:`~safetyfilter.joint_limits` (URDF position limits, 14 rows, relative degree 2, and
      velocity limits, 14 rows, relative degree 1, braking at half the acceleration limits);
    - nominal: the admittance above towards a fixed reference (the box centre, the ready orientation), mapped to
      joint accelerations by :class:`~safetyfilter.harness.JointSpaceNominal` (damped pseudo-inverse, null-space posture
      towards ``q_home``);
    - input bounds: Franka's joint acceleration limits ``[15, 7.5, 10, 12.5, 15, 20, 20]`` rad/s^2 (a QP backend
      gets them, with ``slack_penalty`` = 1e6 so that a step too tight to brake returns the least-violating
      command as ``relaxed``; the applied command is clipped to them);
    - human wrench: :class:`~safetyfilter.harness.RandomPushes` with ``seed``, pushes up to ``max_force`` = 50 N and
      twists up to ``max_torque`` = 5 N m at the TCP (magnitudes uniform in [0.25, 1] of these; ramps 0.15-0.4 s,
      holds 0.1-0.8 s). The x faces need 39 N and the z faces 45 N to be held against the spring (y: 81 N), 3.1 N m
      holds the cone; the Panda's wrist (12 Nm) saturates at about 46 N along x, 54 N along y or 10-12 N m, so
      saturation happens only in the strongest pushes, as in the seed's Fig. 11. With ``seed`` = 36 (default) the
      5 s run meets ``x_min``, ``x_max`` and the cone and saturates the wrist three times; at this force most
      seeds meet one face or none;
    - tracking robot: :class:`~safetyfilter.harness.ComputedTorquePlant` (computed torque, ``kp`` 900, ``kd`` 60, URDF
      torque limits 87 / 12 N m, the measured wrench fed forward, explicit Euler): the actual state equals the
      desired one until a torque saturates; or ``plant_kind="perfect"``;
    - ``duration`` 5 s, the law parameters: library defaults.

    Parameters
    ----------
    duration
        Simulated seconds.
    seed
        Seed of the random pushes.
    max_force, max_torque
        The largest push (N) and twist (N m) at the TCP.
    gamma_cart
        Braking of the box rows (m/s^2, < 0).
    plant_kind
        The tracking robot: ``"computed-torque"`` or ``"perfect"``.

    Returns
    -------
    safetyfilter.harness.scenarios.Scenario
        The scenario, ready for :func:`~safetyfilter.harness.simulate`.

    Raises
    ------
    ValueError
        For an unknown ``plant_kind``, ``gamma_cart >= 0``, a ``duration`` shorter than a step, or a negative
        ``max_force`` or ``max_torque``.
    ImportError
        Without the ``robots`` extra (example-robot-data) or Pinocchio.
    """
    if plant_kind not in PLANTS:
        raise ConfigurationError(f"plant must be one of {PLANTS}, got {plant_kind!r}")
    gamma_cart = float(gamma_cart)
    if not gamma_cart < 0:
        raise ConfigurationError(f"gamma_cart must be < 0, got {gamma_cart!r}")
    from ...systems.manipulator import Manipulator  # Pinocchio: only when a Panda scenario is built
    from ..nominal.joint_space import JointSpaceNominal
    from ..plants.computed_torque import ComputedTorquePlant

    dt = TABLE_I["T_A"]
    lower, upper = np.array(EXPERIMENT_BOX["lower"]), np.array(EXPERIMENT_BOX["upper"])
    centre = 0.5 * (lower + upper)
    p_home, R_home = ready_pose()
    base = centre - p_home
    robot = Manipulator.panda(dt, base_position=base)
    box = CartesianBox(lower, upper, gamma=gamma_cart, name="box")
    cone = OrientationCone(axis=[0, 1, 0], reference=R_home[:, 1], max_angle=np.deg2rad(TABLE_I["alpha_max_deg"]),
                           gamma=TABLE_I["gamma_rot"], name="cone")
    constraints = ConstraintSet([box, cone, *joint_limits(robot)])
    ref = FixedPose(centre, from_matrix(R_home))
    nominal = JointSpaceNominal(robot, admittance(ref))
    plant = ComputedTorquePlant(robot) if plant_kind == "computed-torque" else PerfectTracking()
    return Scenario(
        name="panda-box", description=SUMMARY, dt=dt, duration=duration, system=robot, constraints=constraints,
        initial_state=robot.state(),
        nominal=nominal, reference=ref, wrench=RandomPushes(seed, duration, max_force, max_torque), plant=plant,
        input_bounds=(robot.u_min, robot.u_max), backend_options={"slack_penalty": SLACK_PENALTY}, seed=seed,
        doc=panda_box.__doc__,
        params={**_common_params(), "robot": "panda", "frame": robot.frame, "plant": plant_kind,
                "base_position": base.round(6).tolist(), "gamma_cart": gamma_cart,
                "gamma_rot": TABLE_I["gamma_rot"], "max_force_N": max_force, "max_torque_Nm": max_torque,
                "box": EXPERIMENT_BOX, "acceleration_limit": robot.acceleration_limit.tolist(),
                "torque_limit": robot.torque_limit.tolist()})


def panda_box_tight_joints(duration: float = 1.5) -> Scenario:
    """``panda-box`` with joint limits tightened until a person's pushes reach them (not registered: it shows the
    joint rows at work; the default run never comes near them).

    Joint 0 within +-0.097 rad of the ready pose (``margin`` 2.8 rad off both URDF limits), velocity limits lowered
    by 1.9 rad/s (0.275 rad/s on joints 0-3, 0.71 rad/s on 4-6); a push of 40 N along +y (joint 0 turns), then
    one of 45 N into x_min with a twist of 4 N m about z; 1.5 s.

    Parameters
    ----------
    duration
        Simulated seconds.

    Returns
    -------
    safetyfilter.harness.scenarios.Scenario
        The scenario, ready for :func:`~safetyfilter.harness.simulate`.

    Raises
    ------
    ImportError
        Without the ``robots`` extra (example-robot-data) or Pinocchio.
    ValueError
        For a ``duration`` shorter than a step.
    """
    _needs_the_panda()
    sc = panda_box(duration=duration)
    box, cone = sc.constraints.constraints[:2]
    rows = joint_limits(sc.system, margin=[2.8, 0, 0, 0, 0, 0, 0], velocity_margin=1.9)
    wrench = Pushes([Push(0.05, 0.2, 0.6, 0.2, (0, 40.0, 0, 0, 0, 0)),
                     Push(0.3, 0.2, 0.5, 0.3, (-45.0, 0, 0, 0, 0, 4.0))])
    return sc.replace(constraints=ConstraintSet([box, cone, *rows]), wrench=wrench)
