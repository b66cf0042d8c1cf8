"""The whole arm among obstacles: a Franka Panda pushed by a person over a cluttered table, and a person's hand.

``panda-clutter`` (a dozen still balls on a table) and ``panda-hand`` (a moving hand) keep every link of the arm
clear (:class:`~safetyfilter.ArmClearance`, :class:`~safetyfilter.SelfClearance`; docs/whole-arm.md). Importing
this module (which registers both) does not load Pinocchio: the factories build the robot when called.
"""

from __future__ import annotations

import math

import numpy as np

from ...constraints import ConstraintSet, HalfSpace, Sphere, joint_limits
from ...errors import ConfigurationError
from ...rotations import from_matrix
from ..control import CartesianAdmittance, FixedPose, PerfectTracking, Push, Pushes, RandomPushes
from ..motion import ObstacleMotion, SpherePath
from .base import Scenario
from .limits import SLACK_PENALTY
from .panda import PLANTS, _needs_the_panda
from .paper import M_O, M_P, TABLE_I
from .registry import register

GAMMA_BODY = -2.0
"""Braking of every body row (m/s^2 along the row's normal), as docs/whole-arm.md suggests; within the
:func:`~safetyfilter.braking_capacity` of the ball, table and hand rows near contact over the default runs, not
of the self rows across the wrist (see the factories' docstrings for the figures)."""

STIFFNESS = 100.0
"""The admittance's translational stiffness (N/m); softer than Table I's 600 N/m so that a person's push of tens
of newtons moves the hand tens of centimetres (50 N: 0.5 m), as far as the table and the obstacles."""

DAMPING = 2.0 * math.sqrt(STIFFNESS * M_P)
"""The admittance's translational damping (N s/m), critical with the inertia ``M_P`` = 10 kg (63.2 N s/m)."""

DISTAL = ("panda_link7", "panda_hand")
"""The links whose self-clearance pairs the scenarios keep, the wrist's last link and the hand (with its fingers)
against every non-adjacent link. These are the links a push can fold back onto the arm; the other pairs (e.g.
the elbow against the base) are left out to keep the step near 400 rows."""

TABLE_HEIGHT = 0.0
"""The table's top (m), the plane the robot's base stands on (the base frame's ``z = 0``)."""

START_CLEARANCE = 0.05
"""The least distance (m) between an obstacle's surface and any body sphere's at the start pose."""

CLUTTER_BOX = ((0.05, -0.5, 0.0), (0.8, 0.5, 0.75))
"""The region obstacle centres are drawn from (m, the robot's base frame), in front of and beside the arm, up
to 0.75 m above the table (the ready pose's hand is at about 0.5 m)."""

HAND_BOX = ((0.3, -0.35, 0.35), (0.65, 0.35, 0.8))
"""The region the hand's waypoints are drawn from (m), around the forearm, wrist and hand at the ready pose, away
from the base (whose links cannot move out of the way)."""

HAND_START = (0.55, -0.55, 0.55)
"""Where the hand waits at the start (m), in front of the robot and to its right, 0.4 m from the arm."""


def admittance_soft(reference) -> CartesianAdmittance:
    """The scenarios' nominal: the seed's admittance with :data:`STIFFNESS` and :data:`DAMPING` (rotation as
    Table I: ``K_o`` 20, ``D_o`` 7, ``M_o`` 1/3)."""
    return CartesianAdmittance(reference, stiffness=STIFFNESS, damping=DAMPING, inertia=M_P,
                               rotational_stiffness=TABLE_I["K_o"], rotational_damping=TABLE_I["D_o"],
                               rotational_inertia=M_O)


def arm_bodies(robot):
    """``(body, arm)``: the Panda's 24 spheres, and the 22 without the base (``panda_link0``), which stands on the
    table and never moves: its rows against the table would be violated at every configuration and against still
    obstacles constant."""
    from ...constraints.body import BodySpheres

    body = BodySpheres.panda(robot)
    arm = BodySpheres(robot, [s for s in body.spheres if s[0] != "panda_link0"])
    return body, arm


PAIR_MARGIN = 0.01
"""The pairs kept are clear by at least this much (m) at ``q_home`` (``default_pairs(body, margin=0.01)``): it
leaves out the Panda's pair 11-17 (``panda_link5`` / ``panda_link7``, 7.5 mm apart at ``q_home``, across joint
6), whose spheres the arm can barely move apart (braking capacity about -0.01 m/s^2 at the ready pose): kept, it
made steps infeasible whenever a push turned joint 6."""


def distal_pairs(body) -> np.ndarray:
    """The self-clearance pairs of :meth:`~safetyfilter.SelfClearance.default_pairs` with ``margin`` =
    :data:`PAIR_MARGIN` that have a sphere on a :data:`DISTAL` link: 103 of the Panda's 185."""
    from ...constraints.body import SelfClearance

    pairs = SelfClearance.default_pairs(body, margin=PAIR_MARGIN)
    links = np.array(body.links)
    keep = np.isin(links[pairs[:, 0]], DISTAL) | np.isin(links[pairs[:, 1]], DISTAL)
    return pairs[keep]


def clutter_layout(seed: int, count: int, start_spheres: tuple[np.ndarray, np.ndarray],
                   radius: tuple[float, float] = (0.04, 0.08)) -> tuple[np.ndarray, np.ndarray]:
    """A seeded layout of ``count`` still balls on the table, none touching the arm at the start.

    Centres uniform in :data:`CLUTTER_BOX`, radii uniform in ``radius``, drawn with
    ``numpy.random.default_rng(seed)`` until ``count`` are kept: a draw is kept if the ball rests on or above the
    table (``z >= TABLE_HEIGHT + R``), its surface is at least :data:`START_CLEARANCE` from every sphere of
    ``start_spheres`` and it does not overlap a ball kept before.

    Parameters
    ----------
    seed : int
        The seed.
    count : int
        Number of balls, >= 1.
    start_spheres : tuple of numpy.ndarray
        ``(centres (n, 3), radii (n,))``: the body spheres at the start pose.
    radius : tuple of float
        ``(low, high)`` radii (m), ``0 < low <= high``.

    Returns
    -------
    tuple of numpy.ndarray
        ``(centres (count, 3), radii (count,))``.

    Raises
    ------
    ValueError
        ``count < 1``, bad radii, or no layout found in 100,000 draws.
    """
    if int(count) < 1:
        raise ConfigurationError(f"obstacles must be >= 1, got {count!r}")
    lo_r, hi_r = float(radius[0]), float(radius[1])
    if not 0 < lo_r <= hi_r:
        raise ConfigurationError(f"obstacle radii must satisfy 0 < low <= high, got {radius!r}")
    rng = np.random.default_rng(seed)
    P, r = start_spheres
    lo, hi = np.array(CLUTTER_BOX[0]), np.array(CLUTTER_BOX[1])
    centres, radii = [], []
    for _ in range(100_000):
        c, R = rng.uniform(lo, hi), rng.uniform(lo_r, hi_r)
        if c[2] < TABLE_HEIGHT + R or (np.linalg.norm(P - c, axis=1) - r - R < START_CLEARANCE).any():
            continue
        if any(np.linalg.norm(c - c2) < R + R2 for c2, R2 in zip(centres, radii, strict=True)):
            continue
        centres.append(c)
        radii.append(R)
        if len(centres) == int(count):
            return np.array(centres), np.array(radii)
    raise ConfigurationError(f"no layout of {count} obstacles found in 100000 draws (seed {seed})")


def _check(duration: float, plant_kind: str) -> None:
    if plant_kind not in PLANTS:
        raise ConfigurationError(f"plant must be one of {PLANTS}, got {plant_kind!r}")
    if not (math.isfinite(float(duration)) and float(duration) > 0):
        raise ConfigurationError(f"duration must be finite and > 0, got {duration!r}")


def _robot_and_rows(plant_kind: str):
    """The robot at the origin, its two bodies, the table and self rows, the joint limits, the plant."""
    from ...constraints.body import ArmClearance, SelfClearance
    from ...systems.manipulator import Manipulator
    from ..plants.computed_torque import ComputedTorquePlant

    robot = Manipulator.panda(TABLE_I["T_A"])
    body, arm = arm_bodies(robot)
    table = ArmClearance(arm, HalfSpace([0.0, 0.0, -1.0], -TABLE_HEIGHT, GAMMA_BODY, name="top"), gamma=GAMMA_BODY,
                         name="table")
    self_rows = SelfClearance(body, gamma=GAMMA_BODY, pairs=distal_pairs(body))
    plant = ComputedTorquePlant(robot) if plant_kind == "computed-torque" else PerfectTracking()
    return robot, body, arm, table, self_rows, joint_limits(robot), plant


def _physical(robot, plant):
    """The robot a model error runs on (``Scenario.physical_plant``): the computed-torque robot beside a perfect
    tracking, which has no masses to get wrong; ``None`` when ``plant`` is the computed-torque one itself."""
    from ..plants.computed_torque import ComputedTorquePlant

    return ComputedTorquePlant(robot) if isinstance(plant, PerfectTracking) else None


def _nominal(robot):
    from ..nominal.joint_space import JointSpaceNominal

    p, R = robot.frame_pose(robot.q_home)
    ref = FixedPose(p, from_matrix(R))
    return JointSpaceNominal(robot, admittance_soft(ref)), ref, p


CLUTTER_SUMMARY = "a Panda pushed over a table with 12 still balls: the whole arm kept clear (417 body and joint rows)"


@register("panda-clutter", requires=_needs_the_panda, summary=CLUTTER_SUMMARY)
def panda_clutter(duration: float = 4.0, seed: int = 7, obstacles: int = 12, max_force: float = 30.0,
                  max_torque: float = 3.0, push_force: float = 80.0, plant_kind: str = "perfect") -> Scenario:
    """A Franka Panda pushed by a person towards a table cluttered with still balls: every link kept above the
    table, clear of every ball and of itself, within its joint limits and acceleration limits.

    Needs the ``robots`` extra (example-robot-data): ``pip install 'safetyfilter[robots]'``.

    Chosen here (no source prescribes the scene):

    - robot: :meth:`~safetyfilter.Manipulator.panda` (fingers locked), its base at the origin with the world's
      axes, standing on the table (the plane ``z = 0``); the run starts at rest at the ready pose ``q_home`` (the
      TCP at (0.307, 0, 0.487) m, pointing down) and the nominal holds that pose;
    - nominal: the seed's admittance (``safetyfilter.harness.scenarios.paper.admittance``) made softer,
      ``K_p`` = 100 N/m, ``D_p`` = 63.2 N s/m (critical with ``M_p`` = 10 kg), rotation as Table I (``K_o`` 20,
      ``D_o`` 7, ``M_o`` 1/3): 50 N moves the hand 0.5 m, as far as the table and the balls;
    - the person's wrench: :class:`~safetyfilter.harness.RandomPushes` (``seed``, up to ``max_force`` = 30 N and
      ``max_torque`` = 3 N m) plus two deliberate pushes of ``push_force`` = 80 N (minimum-jerk rise and fall
      0.3 s): at 1.0 s for 0.8 s towards the ball nearest the TCP, at 2.2 s for 1.6 s straight down towards the
      table (with the default seed the balls under the hand stop it 15 mm above the table);
    - ``obstacles`` = 12 still balls (:func:`clutter_layout` with ``seed``): radii 4-8 cm, centres in
      x 0.05-0.8, y -0.5-0.5, z up to 0.75 m, resting on or above the table, each at least 5 cm from every body
      sphere at the start and not overlapping another;
    - rows: the arm's 22 spheres without the base (:func:`arm_bodies`) against every ball (264 rows) and the
      table (22), self-clearance of the pairs with a sphere on ``panda_link7`` or the hand, clear by 1 cm at
      ``q_home`` (:func:`distal_pairs`: 103 pairs), and :func:`~safetyfilter.joint_limits` as ``panda-box`` (28):
      **417 rows** at the default
      ``obstacles``; ``gamma`` = -2 m/s^2 on every body row (:data:`GAMMA_BODY`), no margin;
    - braking: :func:`~safetyfilter.braking_capacity` with the Panda's acceleration limits over the default run's
      states (``discrete``, ``qp:daqp``, every 10th of 4000 steps), on the rows within 3 cm of contact: the ball
      rows had -6.1 m/s^2 at worst (513 row-states), the table rows -4.9 (25): -2 is within reach with 4 m/s^2
      left for the rows sharing the joints. The self rows within 3 cm (pairs across the wrist, 21-35 mm apart at
      ``q_home``) had only -0.8 m/s^2 at worst (133 row-states): -2 is not deliverable there, and a step that
      needs it is ``relaxed`` (its ``detail`` names the row); the default run never came closer than 20 mm on
      them;
    - input bounds: the Panda's joint acceleration limits (``robot.u_min``, ``robot.u_max``), so ``safetyfilter
      run`` picks ``qp:daqp``; QP backends built by name get ``slack_penalty`` 1e6 (an infeasible step returns the
      least-violating command, status ``relaxed``, its ``detail`` naming the rows);
    - tracking robot: ``plant_kind="perfect"`` (default: the metrics are the filtered trajectory's) or
      ``"computed-torque"`` (as ``panda-box``: the metrics then include the actual robot's, e.g.
      ``overshoot_actual``). A ``model_error`` perturbation needs masses to get wrong: with the default the
      scenario runs it on the computed-torque robot (its ``physical_plant``; ``params["plant"]`` says
      ``computed-torque``), so every perturbation of the ``families`` suite runs. Perfect stays the default
      because the filtered (desired) trajectory, statuses and body rows are the same with either robot (the
      filter sees the desired state) and the perfect one costs least: with computed-torque a 4 s run
      (``discrete``, ``qp:daqp``) took about the same CPU here on ``panda-clutter`` and 1.8 times as much on
      ``panda-hand`` (the actual robot's rows are evaluated after the run, the moving hand replayed step by
      step);
    - ``duration`` 4 s, the law parameters: library defaults.

    Parameters
    ----------
    duration
        Simulated seconds.
    seed
        Seed of the random pushes and of the layout.
    obstacles
        Number of balls (each adds 22 rows).
    max_force, max_torque
        The largest random push (N) and twist (N m) at the TCP.
    push_force
        The deliberate pushes' force (N).
    plant_kind
        The tracking robot: ``"perfect"`` or ``"computed-torque"``.

    Returns
    -------
    safetyfilter.harness.scenarios.Scenario

    Raises
    ------
    ValueError
        An unknown ``plant_kind``, a bad ``duration``, ``obstacles < 1``, a negative force.
    ImportError
        Without the ``robots`` extra (example-robot-data) or Pinocchio.
    """
    _check(duration, plant_kind)
    from ...constraints.body import ArmClearance

    robot, body, arm, table, self_rows, limits, plant = _robot_and_rows(plant_kind)
    nominal, ref, p_home = _nominal(robot)
    centres, radii = clutter_layout(seed, obstacles, (body.positions(robot.q_home), body.radii))
    balls = Sphere(centres, radii, GAMMA_BODY, keep="out", name="balls")
    rows = ArmClearance(arm, balls, gamma=GAMMA_BODY, name="arm")
    nearest = centres[int(np.argmin(np.linalg.norm(centres - p_home, axis=1)))]
    towards = (nearest - p_home) / np.linalg.norm(nearest - p_home)
    force = float(push_force)
    if not (math.isfinite(force) and force >= 0):
        raise ConfigurationError(f"push_force must be finite and >= 0, got {push_force!r}")
    deliberate = [Push(1.0, 0.3, 0.2, 0.3, (*(force * towards), 0.0, 0.0, 0.0)),
                  Push(2.2, 0.3, 1.0, 0.3, (0.0, 0.0, -force, 0.0, 0.0, 0.0))]
    wrench = Pushes([*RandomPushes(seed, duration, max_force, max_torque).pushes, *deliberate])
    constraints = ConstraintSet([rows, table, self_rows, *limits])
    return Scenario(
        name="panda-clutter", description=CLUTTER_SUMMARY, dt=TABLE_I["T_A"], duration=duration, system=robot,
        constraints=constraints, initial_state=robot.state(), nominal=nominal, reference=ref, wrench=wrench,
        plant=plant, input_bounds=(robot.u_min, robot.u_max), backend_options={"slack_penalty": SLACK_PENALTY},
        seed=seed, doc=panda_clutter.__doc__, physical_plant=_physical(robot, plant),
        params={"robot": "panda", "plant": plant_kind, "rows": constraints.size, "obstacles": int(obstacles),
                "obstacle_centres": centres.round(4).tolist(), "obstacle_radii": radii.round(4).tolist(),
                "table_height": TABLE_HEIGHT, "gamma_body": GAMMA_BODY, "self_pairs": int(self_rows.size),
                "stiffness": STIFFNESS, "damping": round(DAMPING, 3), "max_force_N": max_force,
                "max_torque_Nm": max_torque, "push_force_N": force, "push_towards": nearest.round(4).tolist(),
                "acceleration_limit": robot.acceleration_limit.tolist()})


HAND_SUMMARY = "a person's hand (a 7 cm ball on a seeded path) approaches a pushed Panda: the whole arm kept clear"

HAND_ACCELERATION = 1.0
"""The hand's largest acceleration (m/s^2) in ``panda-hand``: within what the arm can brake at every state of the
default run, with the rows' ``gamma`` = -2 (see :func:`panda_hand`)."""


@register("panda-hand", requires=_needs_the_panda, summary=HAND_SUMMARY)
def panda_hand(duration: float = 4.0, seed: int = 11, hand_radius: float = 0.07,
               hand_acceleration: float = HAND_ACCELERATION, waypoints: int = 4, hand_known: bool = True,
               max_force: float = 30.0, max_torque: float = 3.0, plant_kind: str = "perfect") -> Scenario:
    """A person's hand, a keep-out ball moving on a seeded path, approaches a Franka Panda that the person's other
    hand pushes: every link kept clear of the hand, above the table and clear of itself, within its joint limits.

    Needs the ``robots`` extra (example-robot-data): ``pip install 'safetyfilter[robots]'``.

    Chosen here:

    - robot, table, start, tracking robot (a model error runs on the computed-torque one), self-clearance pairs
      and joint limits as ``panda-clutter``; the
      nominal as there too: the admittance with ``K_p`` = 100 N/m, ``D_p`` = 63.2 N s/m (critical with
      ``M_p`` = 10 kg), rotation as Table I, towards the ready pose;
      random pushes only (``seed``, up to ``max_force`` = 30 N, ``max_torque`` = 3 N m);
    - the hand: a :class:`~safetyfilter.Sphere` ``keep="out"`` of ``hand_radius`` = 7 cm (a fist), built moving
      (``velocity`` and ``acceleration`` given, zero at the start), driven by
      :class:`~safetyfilter.harness.motion.ObstacleMotion` along a :class:`~safetyfilter.harness.motion.SpherePath`:
      from (0.55, -0.55, 0.55) m, after 0.3 s, through ``waypoints`` = 4 points drawn with ``seed`` in x 0.3-0.65,
      y -0.35-0.35, z 0.35-0.8 m (around the forearm, wrist and hand at the start; away from the base, whose links
      cannot move aside), resting 0.2 s at each, every move minimum-jerk with peak acceleration
      ``hand_acceleration`` = 1 m/s^2. With ``hand_known`` (default) the rows get the hand's velocity and
      acceleration (a tracker that estimates them); ``False``: its position only, taken as still at every step;
    - rows: the arm's 22 spheres without the base against the hand (22) and the table (22), 103 self pairs, 28
      joint rows: **175 rows**; ``gamma`` -2 m/s^2 on the body rows;
    - braking: the hand's acceleration enters the rows' ``b`` (the pseudo input is the relative acceleration), so
      :func:`~safetyfilter.braking_capacity` over the default run's states (``discrete``, ``qp:daqp``, every
      10th step) includes it: on the hand's rows within 3 cm of contact the worst capacity was -7.2 m/s^2 (473
      row-states), -2 within reach with 5 m/s^2 to spare, so a hand accelerating at 1 m/s^2 is braked for (the
      self rows: as ``panda-clutter``, -0.4 m/s^2 at worst within 3 cm). With ``hand_acceleration`` = 30 m/s^2
      the hand's rows reach a capacity of +27 m/s^2 (no command keeps ``h`` from accelerating up): the steps it
      makes infeasible are ``relaxed`` (or ``fallback``) with the rows named in their ``detail``, the steps that
      then start inside the hand ``recovering`` (never ``ok`` or ``corrected``);
    - input bounds, backend options: as ``panda-clutter``; ``duration`` 4 s.

    Parameters
    ----------
    duration
        Simulated seconds.
    seed
        Seed of the random pushes and of the hand's waypoints.
    hand_radius
        The hand's radius (m), > 0.
    hand_acceleration
        The hand's largest acceleration (m/s^2), > 0.
    waypoints
        Number of waypoints, >= 1.
    hand_known
        Whether the rows get the hand's velocity and acceleration.
    max_force, max_torque
        The largest random push (N) and twist (N m) at the TCP.
    plant_kind
        The tracking robot: ``"perfect"`` or ``"computed-torque"``.

    Returns
    -------
    safetyfilter.harness.scenarios.Scenario

    Raises
    ------
    ValueError
        An unknown ``plant_kind``, a bad ``duration``, ``hand_radius`` or ``hand_acceleration`` not > 0,
        ``waypoints < 1``.
    ImportError
        Without the ``robots`` extra (example-robot-data) or Pinocchio.
    """
    _check(duration, plant_kind)
    if not isinstance(hand_known, bool):
        raise ConfigurationError(f"hand_known must be True or False, got {hand_known!r}")
    from ...constraints.body import ArmClearance

    robot, _, arm, table, self_rows, limits, plant = _robot_and_rows(plant_kind)
    nominal, ref, _ = _nominal(robot)
    hand = Sphere(HAND_START, hand_radius, GAMMA_BODY, keep="out", name="hand", velocity=np.zeros(3),
                  acceleration=np.zeros(3))
    rows = ArmClearance(arm, hand, gamma=GAMMA_BODY, name="arm")
    path = SpherePath.random(seed, HAND_START, HAND_BOX[0], HAND_BOX[1], waypoints, hand_acceleration, delay=0.3,
                             dwell=0.2)
    motion = ObstacleMotion(rows.obstacles[0], path, known=hand_known)
    constraints = ConstraintSet([rows, table, self_rows, *limits])
    return Scenario(
        name="panda-hand", description=HAND_SUMMARY, dt=TABLE_I["T_A"], duration=duration, system=robot,
        constraints=constraints, initial_state=robot.state(), nominal=nominal, reference=ref,
        wrench=RandomPushes(seed, duration, max_force, max_torque), plant=plant,
        input_bounds=(robot.u_min, robot.u_max), backend_options={"slack_penalty": SLACK_PENALTY}, seed=seed,
        doc=panda_hand.__doc__, motions=(motion,), physical_plant=_physical(robot, plant),
        params={"robot": "panda", "plant": plant_kind, "rows": constraints.size, "hand_radius": float(hand_radius),
                "hand_acceleration": float(hand_acceleration), "hand_known": hand_known,
                "table_height": TABLE_HEIGHT, "gamma_body": GAMMA_BODY, "self_pairs": int(self_rows.size),
                "stiffness": STIFFNESS, "damping": round(DAMPING, 3), "max_force_N": max_force,
                "max_torque_Nm": max_torque, "acceleration_limit": robot.acceleration_limit.tolist()})
