"""The standing fuzz matrix (issue 20 item 7): every built-in row type x every law x {analytic, qp:daqp,
qp:osqp} x {no bounds, bounds} x state families that include the singular points, checked against the
documented invariants.

Used by ``tests/test_fuzz_matrix.py`` (a fast slice in the default run, the long run marked ``slow``) and by
``benchmarks/fuzz_matrix.py`` (the long matrix, with figures). Every check returns a list of failure messages
(empty: the invariant holds); each message names the cell, the invariant and the state, so a failure is its
own reproducer (:func:`reproducer`).

The invariants (docs/concepts.md, docs/laws.md, docs/backends.md, the docstrings of ``SafetyFilter``,
``FilterResult``, ``Status`` and the laws):

1. ``met``: an ``ok``/``corrected`` step meets every active row (``A u + b <= zhat``) and every row's guard
   (``LawResult.bound`` of the law, evaluated independently on the step's ``h, hdot, z_nom``), to 1e-6;
2. ``bounds``: every returned command but a ``fallback`` is within the input bounds (to 1e-9);
3. ``deep``: deep inside the set (every row's ``h``, ``Phi`` of (6) and the law's ``phi`` at most ``-size / 4``:
   far from every face and slow enough to stop far from it; ``u_nom`` within the bounds) the step is ``ok``
   and ``u == u_nom``;
4. ``penetration``: an episode from an admissible start stays within the law's documented bound: the Euler
   bound :func:`safetyfilter.harness.metrics.penetration_bound` for ``conventional`` and ``reduced``; no
   penetration (``h <= 1e-12``) on every row for ``discrete`` (its exact prediction) and on linear rows for
   ``ecbf`` and ``dcbf``; nothing is promised for ``reduced-paper`` nor for nonlinear rows under the CBFs
   (measured and counted only);
5. ``recovery``: on a ``recovering`` step, if some command within the bounds meets the held rows' bounds and
   brings a violated row back (``z_v <= 0``; ``scipy.optimize.linprog`` as the oracle) and, with several
   violated rows, gives every one of them ``z_v <= max(0, zhat_v)`` at once, the filter's command does not push
   a violated row outward (``z_v <= max(0, zhat_v) + tol``, the tolerance including the QP's documented stage-1
   weight and OSQP's tolerance); not for ``reduced-paper``, which as printed keeps the nominal command on
   violated rows with ``hdot <= 0`` (docs/laws.md, "Recovery");
6. ``detail``: every status but ``ok``/``corrected`` has a non-empty ``detail``; ``ok``/``corrected`` have
   ``detail is None``;
7. ``finite``: ``u`` is finite.
"""

from __future__ import annotations

import functools
import math
from collections import Counter, defaultdict
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linprog

import safetyfilter as sf
from safetyfilter.backends.qp import RECOVERY_MARGIN, RECOVERY_WEIGHT
from safetyfilter.harness.metrics import penetration_bound
from safetyfilter.laws import invariance_function
from safetyfilter.rotations import quat_exp, quat_log

T = 1e-3
U_CART = 100.0  # the Cartesian cells' input bounds (m/s^2 and rad/s^2); the rows' gamma is -18 and -12
SLACK = 1e6
TOL = 1e-6  # the statuses' tolerance (docs/concepts.md)
OSQP_RECOVERY_TOL = 1e-5  # how far OSQP's recovery stages may leave a violated row above its target, relative
LAWS = tuple(sf.LAW_NAMES)
ROW_TYPES = ("box", "halfspace", "sphere-in", "sphere-out", "cone", "joints", "panda-task", "panda-keepout")
PANDA_ROWS = ("joints", "panda-task", "panda-keepout")
BACKENDS = (("analytic", False), ("qp:daqp", False), ("qp:daqp", True), ("qp:osqp", False), ("qp:osqp", True))
FAMILIES = ("inside", "boundary", "deep", "outside", "outward")
INVARIANTS = ("met", "bounds", "deep", "penetration", "recovery", "detail", "finite")
MOVING_ROW_TYPES = ("halfspace-moving", "sphere-out-moving")  # the geometry moves (update() every step)
MOVING_LAWS = ("conventional", "discrete", "ecbf")  # a small slice: the CI budget
MOVING_BACKENDS = (("analytic", False), ("qp:daqp", True))
MOTION_AMPLITUDE, MOTION_OMEGA, MOTION_PHASE = 0.01, 4.0 * math.pi, 0.7  # m, rad/s: |a| <= 1.6 m/s^2, |v| <= 0.13
_MOTION_DIRECTION = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)
LINEAR_ROWS = ("box", "halfspace", "joints")  # rows linear in the position: the discrete law and CBFs are exact
BOUNDED_LAWS = ("conventional", "reduced")  # the laws the Euler bound is derived for

# the Cartesian sets, all around the origin (size: the row's scale for "deep inside", h <= -size / 4)
HALF = 0.2  # box half-width, the tetrahedron's inradius, the keep-in sphere's radius
KEEP_OUT_RADIUS = 0.1
CONE_MAX = 0.5  # rad; axis zone max / 2 = 0.25
_TETRA = np.array([[1.0, 1.0, 1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0]]) / math.sqrt(3.0)
SINGULAR_OFFSETS = (0.0, 1e-300, 1e-12, 1e-9, 1e-6, 1e-3, 2e-2)
KEEPOUT_SIZE = 0.2  # panda-keepout: the row scale of the body spheres' keep-out box rows (m)
KEEPOUT_PLACES = ("face", "edge", "corner", "inside", "centre")  # where a sphere centre is put on the box


def cells(row_types=ROW_TYPES, laws=LAWS, backends=BACKENDS):
    """Every (row type, law, backend, bounded) of the matrix."""
    return [(r, law, b, bounded) for r in row_types for law in laws for b, bounded in backends]


def moving_cells():
    """The moving-geometry slice: moving half-spaces and keep-out spheres x a few laws and backends."""
    return cells(MOVING_ROW_TYPES, MOVING_LAWS, MOVING_BACKENDS)


def motion(t: float) -> tuple[float, float, float]:
    """The geometry's displacement, velocity and acceleration at time ``t`` (a sinusoid)."""
    w, ph = MOTION_OMEGA, MOTION_PHASE
    x = MOTION_AMPLITUDE * math.sin(w * t + ph)
    return x, MOTION_AMPLITUDE * w * math.cos(w * t + ph), -w * w * x


def move(cell, t: float) -> None:
    """Put a moving cell's geometry where it is at ``t`` (with its velocity and acceleration), as a user's loop
    would before each step; nothing for the other cells."""
    if not cell.row_type.endswith("-moving"):
        return
    (con,) = cell.filt.constraints.constraints
    x, v, a = motion(t)
    if cell.base == "halfspace":  # the tetrahedron's faces move out and in together
        con.update(offset=HALF + x, velocity=v, acceleration=a)
    else:
        e = _MOTION_DIRECTION
        con.update(center=x * e, velocity=v * e, acceleration=a * e)


def cell_id(cell) -> str:
    r, law, b, bounded = cell
    return f"{r}-{law}-{b}-{'bounds' if bounded else 'free'}"


# --- the systems and filters --------------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def panda():
    """The panda-box scenario's robot and rows (built once: Pinocchio)."""
    sc = sf.scenarios.get("panda-box")
    box, cone, *joints = sc.constraints.constraints
    return sc.system, (box, cone), tuple(joints)


def constraints_of(row_type: str) -> list:
    x, v, a = motion(0.0)
    if row_type == "halfspace-moving":
        return [sf.HalfSpace(_TETRA, HALF + x, gamma=-18.0, velocity=v, acceleration=a)]
    if row_type == "sphere-out-moving":
        e = _MOTION_DIRECTION
        return [sf.Sphere(x * e, KEEP_OUT_RADIUS, gamma=-18.0, keep="out", velocity=v * e, acceleration=a * e)]
    if row_type == "box":
        return [sf.CartesianBox([-HALF] * 3, [HALF] * 3, gamma=-18.0)]
    if row_type == "halfspace":
        return [sf.HalfSpace(_TETRA, HALF, gamma=-18.0)]
    if row_type == "sphere-in":
        return [sf.Sphere([0.0, 0.0, 0.0], HALF, gamma=-18.0, keep="in")]
    if row_type == "sphere-out":
        return [sf.Sphere([0.0, 0.0, 0.0], KEEP_OUT_RADIUS, gamma=-18.0, keep="out")]
    if row_type == "cone":
        return [sf.OrientationCone([0, 0, 1], [0, 0, 1], CONE_MAX, gamma=-12.0)]
    if row_type == "joints":
        return list(panda()[2])
    if row_type == "panda-task":
        return list(panda()[1])
    if row_type == "panda-keepout":  # (a box of its own per cell: the states put it where they need it)
        return [sf.ArmClearance(panda_body(), sf.BoxObstacle([2.0, 2.0, 2.0], [2.2, 2.2, 2.2], name="bin"),
                                gamma=-6.0, margin=0.01, name="arm")]
    raise ValueError(row_type)


KEEPOUT_SPHERES = (6, 23)
"""panda-keepout's spheres: of the Panda's model, one on link 3 and one on the hand, at least 28 cm apart
(surface to surface) within 0.5 rad of the home pose, so that a box of at most 10 cm a side put on one of them
holds not the other: the cell is about the box row's singular points. Left out: several spheres of one link
deep in one box, whose violated rows are nearly dependent (there the QP's stage-1 regularization trades a
violated row's z against |du| beyond this matrix's recovery margins), and the spheres near the base, which
some face normals do not see (A ~ 1e-17: the oracle's linear program calls such a row unbounded)."""


@functools.lru_cache(maxsize=1)
def panda_body() -> sf.BodySpheres:
    """The panda-keepout cell's body spheres (``KEEPOUT_SPHERES``) on the panda-box robot."""
    robot = panda()[0]
    model = sf.BodySpheres.panda(robot)
    return sf.BodySpheres(robot, [model.spheres[i] for i in KEEPOUT_SPHERES])


def row_sizes(row_type: str, cons: sf.ConstraintSet) -> np.ndarray:
    """Each row's scale: 'deep inside' is h <= -size / 4 on every row."""
    m = cons.size
    if row_type in ("box", "halfspace", "sphere-in"):
        return np.full(m, 2 * HALF)
    if row_type == "sphere-out":
        return np.full(m, 2 * KEEP_OUT_RADIUS)
    if row_type == "cone":
        return np.full(m, CONE_MAX)
    if row_type == "panda-keepout":
        return np.full(m, KEEPOUT_SIZE)
    robot, (box, cone), _ = panda()
    if row_type == "joints":
        rng = robot.position_upper - robot.position_lower
        return np.concatenate([rng, rng, 2 * robot.velocity_limit, 2 * robot.velocity_limit])
    width = box.upper - box.lower
    return np.concatenate([width, width, [cone.max_angle] * 2])


@dataclass
class Cell:
    """One cell of the matrix: the filter and what the checks need to know about it."""

    row_type: str
    law_name: str
    backend_name: str
    bounded: bool
    filt: sf.SafetyFilter = field(repr=False)
    law: object = field(repr=False)
    system: object = field(repr=False)
    sizes: np.ndarray = field(repr=False)
    u_min: np.ndarray | None = field(repr=False)
    u_max: np.ndarray | None = field(repr=False)
    kernel: object = field(default=None, repr=False)  # the law bound apart from the filter's, for the checks

    @property
    def name(self) -> str:
        return cell_id((self.row_type, self.law_name, self.backend_name, self.bounded))

    @property
    def joint(self) -> bool:
        return self.row_type in PANDA_ROWS

    @property
    def base(self) -> str:
        """The row type without ``-moving`` (the states are drawn around the geometry's mean place)."""
        return self.row_type.removesuffix("-moving")


def make_cell(row_type: str, law_name: str, backend_name: str, bounded: bool, engine: str = "auto") -> Cell:
    """A fresh filter for the cell (nothing carried between examples: no warm start) on ``engine``."""
    if bounded and backend_name == "analytic":
        raise ValueError("the analytic backend has no input bounds")
    if row_type in PANDA_ROWS:
        system = panda()[0]
        lo, hi = (system.u_min, system.u_max) if bounded else (None, None)
    else:
        system = sf.CartesianSystem(T)
        lo, hi = (np.full(6, -U_CART), np.full(6, U_CART)) if bounded else (None, None)
    cons = sf.ConstraintSet(constraints_of(row_type))
    law = sf.make_law(law_name, dt=T)
    if backend_name == "analytic":
        backend = sf.backend("analytic")
    else:
        opts = {"slack_penalty": SLACK}
        if bounded:
            opts.update(u_min=lo, u_max=hi)
        backend = sf.backend(backend_name, **opts)
    filt = sf.SafetyFilter(cons, law, backend, system=system, engine=engine)
    return Cell(row_type, law_name, backend_name, bounded, filt, law, system,
                row_sizes(row_type.removesuffix("-moving"), cons), lo, hi)


# --- states -------------------------------------------------------------------------------------------------


def _unit(rng, n=3) -> np.ndarray:
    v = rng.normal(size=n)
    return v / np.linalg.norm(v)


def _tilt(alpha: float, rng) -> np.ndarray:
    """A quaternion whose body z axis is at angle alpha from the world z axis (a random spin first)."""
    phi = rng.uniform(0, 2 * np.pi)
    spin = quat_exp(np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)]))
    tilt = quat_exp(alpha * np.array([np.cos(phi), np.sin(phi), 0.0]))
    from safetyfilter.rotations import quat_multiply

    return quat_multiply(tilt, spin), np.array([np.cos(phi), np.sin(phi), 0.0])


def _inside_point(row_type: str, rng) -> np.ndarray:
    if row_type == "box":
        return rng.uniform(-HALF, HALF, 3)
    if row_type == "halfspace":
        while True:
            p = rng.uniform(-3 * HALF, 3 * HALF, 3)
            if (_TETRA @ p <= HALF).all():
                return p
    if row_type == "sphere-in":
        return _unit(rng) * HALF * rng.uniform() ** (1 / 3)
    if row_type == "sphere-out":
        return _unit(rng) * rng.uniform(KEEP_OUT_RADIUS, 5 * KEEP_OUT_RADIUS)
    return rng.uniform(-1, 1, 3)


def _normal_at(row_type: str, p: np.ndarray) -> np.ndarray:
    """The outward normal of the nearest face (the direction 'outward')."""
    if row_type == "box":
        i = int(np.argmax(np.abs(p)))
        n = np.zeros(3)
        n[i] = np.sign(p[i]) or 1.0
        return n
    if row_type == "halfspace":
        return _TETRA[int(np.argmax(_TETRA @ p))]
    rho = np.linalg.norm(p)
    n = p / rho if rho > 0 else np.array([1.0, 0.0, 0.0])
    return n if row_type == "sphere-in" else -n


def _boundary_point(row_type: str, rng) -> np.ndarray:
    if row_type == "box":
        p = rng.uniform(-HALF, HALF, 3)
        p[rng.integers(3)] = HALF * rng.choice([-1.0, 1.0])
        return p
    if row_type == "halfspace":
        while True:
            p = _inside_point(row_type, rng)
            n = _TETRA[rng.integers(4)]
            p = p - (n @ p - HALF) * n
            if (_TETRA @ p <= HALF + 1e-15).all():
                return p
    if row_type == "sphere-in":
        return _unit(rng) * HALF
    return _unit(rng) * KEEP_OUT_RADIUS


def _outside_point(row_type: str, rng) -> np.ndarray:
    depth = float(rng.choice([1e-8, 1e-4, 1e-2, 0.1, 1.0])) * rng.uniform(0.5, 1.0)
    if row_type in ("box", "halfspace"):
        p = _boundary_point(row_type, rng)
        return p + depth * _normal_at(row_type, p)
    if row_type == "sphere-in":
        return _unit(rng) * (HALF + depth)
    # keep-out: inside the sphere, down to its centre (the singular point)
    rho = float(rng.choice([0.0, 1e-300, 1e-12, 1e-6, 1e-3, rng.uniform(0, KEEP_OUT_RADIUS)]))
    return _unit(rng) * rho


def _scale_into_kernel(cell: Cell, state, rng) -> None:
    """Scale the velocity (in place) until every row is in the law's own kernel (``phi <= 0``)."""
    cons = cell.filt.constraints
    twist = state.v if cell.joint else state.twist
    v0 = twist.copy()

    def worst(s):
        twist[:] = s * v0
        rows = cons.evaluate_state(cell.system, state)
        phi = cell.law.evaluate(rows.h, rows.hdot, 0.0, cons.gamma, cons.relative_degree).phi
        return float(phi.max())

    if worst(1.0) <= 0:
        return
    lo, hi = 0.0, 1.0
    if worst(0.0) > 0:
        twist[:] = 0.0
        return
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if worst(mid) <= 0 else (lo, mid)
    worst(lo * rng.uniform(0.9, 1.0))


def cartesian_state(cell: Cell, family: str, rng):
    """A state of the family for a Cartesian cell, and a nominal command."""
    r = cell.base
    u_nom = rng.uniform(-50, 50, 6) * rng.choice([0.0, 0.2, 1.0])
    if r == "cone":
        p = rng.uniform(-1, 1, 3)
        zone = 0.5 * CONE_MAX
        alpha = {"inside": rng.uniform(0, CONE_MAX), "boundary": CONE_MAX,
                 "deep": float(rng.choice([*SINGULAR_OFFSETS, zone, 0.3])),
                 "outside": float(rng.choice([np.pi, np.pi - 1e-9, np.pi - 1e-3, rng.uniform(CONE_MAX, np.pi),
                                              CONE_MAX + 1e-8])),
                 "outward": CONE_MAX - float(rng.choice([0.0, 1e-6, 1e-3, 0.05]))}[family]
        q, tilt_axis = _tilt(alpha, rng)
        v = _unit(rng) * rng.uniform(0, 2)
        w = _unit(rng) * rng.uniform(0, 2)
        if family == "deep":
            v, w, u_nom = v * 0.15, w * 0.15, rng.uniform(-10, 10, 6)
        elif family == "outward":
            w = tilt_axis * rng.uniform(1, 15) + _unit(rng) * rng.uniform(0, 1)
        elif family == "outside":
            w = w * rng.uniform(0, 3)
        state = sf.CartesianState(p, q, v, w)
    else:
        v = _unit(rng) * rng.uniform(0, 2)
        if family == "inside":
            p = _inside_point(r, rng)
        elif family == "boundary":
            p = _boundary_point(r, rng)
        elif family == "deep":
            if r == "sphere-out":
                p = _unit(rng) * rng.uniform(1.5 * KEEP_OUT_RADIUS, 5 * KEEP_OUT_RADIUS)
            else:  # at or near the centre: the keep-in sphere's singular point
                p = _unit(rng) * float(rng.choice(SINGULAR_OFFSETS))
            v, u_nom = v * 0.15, rng.uniform(-10, 10, 6)
        elif family == "outside":
            p = _outside_point(r, rng)
            v = v * rng.uniform(0, 3)
        else:  # outward: on or just inside a face, moving out fast
            p = _boundary_point(r, rng)
            n = _normal_at(r, p)
            p = p - float(rng.choice([0.0, 1e-9, 1e-4, 1e-2])) * n
            v = n * rng.uniform(1, 6) + _unit(rng) * rng.uniform(0, 1)
        w = _unit(rng) * rng.uniform(0, 2) * (0.15 if family == "deep" else 1.0)
        state = sf.CartesianState(p, quat_exp(_unit(rng) * rng.uniform(0, np.pi)), v, w)
    if family == "inside" and rng.uniform() < 0.7:
        _scale_into_kernel(cell, state, rng)
    return state, u_nom


def _panda_rows_max(cell: Cell, q: np.ndarray, v: np.ndarray) -> float:
    rows = cell.filt.constraints.evaluate_state(cell.system, sf.JointState(q, v))
    return float(rows.h.max())


def _keepout_corners(c: np.ndarray, place: str, gap: float, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Corners of a box with the point ``c`` on it (``place``: on a face, an edge, a corner, inside it, on its
    centre) and pushed ``gap`` out of it along the outward normal ``n`` there (the third value; ``gap < 0``:
    into it). Sizes 5 to 10 cm (``KEEPOUT_SPHERES``)."""
    size = rng.uniform(0.05, 0.1, 3)
    if place in ("inside", "centre"):
        f = np.full(3, 0.5) if place == "centre" else rng.uniform(0.1, 0.9, 3)
        lower = c - f * size
        return lower, lower + size, np.array([-1.0, 0.0, 0.0])  # (the outward normal of the first face)
    k = {"face": 1, "edge": 2, "corner": 3}[place]
    axes = rng.permutation(3)[:k]  # the axes on which c is on a face
    side = rng.choice([-1.0, 1.0], 3)
    f = rng.uniform(0.1, 0.9, 3)  # across the other axes: within the face
    f[axes] = np.where(side[axes] > 0, 1.0, 0.0)  # c on the upper face (f = 1) or the lower one (f = 0)
    n = np.zeros(3)
    n[axes] = np.where(side[axes] > 0, 1.0, -1.0)
    n /= np.linalg.norm(n)
    lower = c - f * size - gap * n  # the box moved by -gap n: c is gap out of it along n
    return lower, lower + size, n


def keepout_state(cell: Cell, family: str, rng):
    """A state of the family for the panda-keepout cell: the box (updated in place) is put on a body sphere's
    surface or centre (the singular points: inside, on a face, an edge, a corner; moving in or out), or clear
    of every sphere (``inside``, ``deep``)."""
    robot = cell.system
    (arm,) = cell.filt.constraints.constraints
    box, body = arm.obstacles[0], arm.body
    amax, vmax = robot.acceleration_limit, robot.velocity_limit
    q = robot.q_home + _unit(rng, 7) * rng.uniform(0, 0.5)
    v = rng.uniform(-1, 1, 7) * vmax * 0.5
    u_nom = rng.uniform(-1, 1, 7) * amax * rng.choice([0.0, 0.2, 0.9])
    P = body.positions(q)
    i = int(rng.integers(body.size))
    grow = body.radii[i] + arm.margin
    motion = {}
    if family in ("boundary", "outside", "outward") and rng.uniform() < 0.5:  # a moving box
        motion = {"velocity": _unit(rng) * rng.uniform(0, 1), "acceleration": _unit(rng) * rng.uniform(0, 3)}
    if family == "boundary":  # sphere i touching the box (h = 0) on a face, an edge or a corner
        lower, upper, _ = _keepout_corners(P[i], str(rng.choice(KEEPOUT_PLACES[:3])), grow, rng)
    elif family == "outside":  # its centre inside, on the surface, or just out of it: the singular points
        place = str(rng.choice(KEEPOUT_PLACES))
        gap = 0.0 if place in ("inside", "centre") else float(rng.choice([0.0, *SINGULAR_OFFSETS[1:5], -1e-3]))
        lower, upper, n = _keepout_corners(P[i], place, gap, rng)
        v = v * rng.uniform(0, 2)
    elif family == "outward":  # sphere i on or just clear of the surface, moving into the box or out of it
        lower, upper, n = _keepout_corners(P[i], str(rng.choice(KEEPOUT_PLACES[:3])),
                                           grow + float(rng.choice([0.0, 1e-9, 1e-4, 1e-2])), rng)
        J = body.kinematics(*_model_data(robot, q, v), v)["J"][i]
        sign = rng.choice([-1.0, 1.0], p=[0.8, 0.2])  # mostly inward (the fast approach), sometimes outward
        v = np.linalg.lstsq(J, sign * n * rng.uniform(0.3, 2.0), rcond=None)[0] + rng.normal(size=7) * 0.05
    else:  # inside: clear of every sphere by up to 10 cm; deep: 1.5 m away and slow
        far = family == "deep"
        for _ in range(50):
            size = rng.uniform(0.05, 0.1, 3)
            centre = P[i] + _unit(rng) * ((1.5 if far else rng.uniform(0.02, 0.1)) + grow + 0.5 * np.linalg.norm(size))
            lower, upper = centre - 0.5 * size, centre + 0.5 * size
            box.update(lower=lower, upper=upper)
            if arm.value_at(q).max() <= (-KEEPOUT_SIZE / 4 if far else 0.0):
                break
        if far:
            v, u_nom = v * 0.02, u_nom * 0.2
    box.update(lower=lower, upper=upper, **motion)
    state = sf.JointState(q, v)
    if family == "inside" and rng.uniform() < 0.7:
        _scale_into_kernel(cell, state, rng)
    return state, u_nom


def _model_data(robot, q, v) -> tuple:
    """The robot's model and a data with this state's kinematics (for the spheres' Jacobians)."""
    kin = robot.kinematics(sf.JointState(q, v))
    return kin.model, kin.data


def panda_state(cell: Cell, family: str, rng):
    """A state of the family for a Panda cell, and a nominal command (joint accelerations)."""
    if cell.row_type == "panda-keepout":
        return keepout_state(cell, family, rng)
    robot = cell.system
    lo, hi, vmax, amax = robot.position_lower, robot.position_upper, robot.velocity_limit, robot.acceleration_limit
    home = robot.q_home
    u_nom = rng.uniform(-1, 1, 7) * amax * rng.choice([0.0, 0.2, 0.9])
    v = rng.uniform(-1, 1, 7) * vmax * 0.8
    if cell.row_type == "joints":
        mid = 0.5 * (lo + hi)
        if family == "inside":
            q = lo + rng.uniform(0, 1, 7) * (hi - lo)
        elif family == "deep":
            q = mid + _unit(rng, 7) * float(rng.choice(SINGULAR_OFFSETS))
            v, u_nom = v * 0.1, u_nom * 0.2
        else:
            q = lo + rng.uniform(0, 1, 7) * (hi - lo)
            j, side = rng.integers(7), rng.choice([-1.0, 1.0])
            edge = hi[j] if side > 0 else lo[j]
            if family == "boundary":
                q[j] = edge
            elif family == "outward":
                q[j] = edge - side * float(rng.choice([0.0, 1e-6, 1e-3]))
                v[j] = side * vmax[j] * rng.uniform(0.5, 1.2)
            else:  # outside: past a position limit or a velocity limit
                if rng.uniform() < 0.5:
                    q[j] = edge + side * float(rng.choice([1e-8, 1e-3, 0.1, 0.5]))
                else:
                    v[j] = side * vmax[j] * rng.uniform(1.01, 2.0)
    else:  # panda-task: box and cone of panda-box; q_home is the box centre on the cone's axis
        d = _unit(rng, 7)
        if family == "deep":
            q = home + d * float(rng.choice(SINGULAR_OFFSETS))
            v, u_nom = v * 0.02, u_nom * 0.2
        elif family == "inside":
            q = home + d * rng.uniform(0, 0.05)
            for _ in range(20):
                if _panda_rows_max(cell, q, 0 * v) <= 0:
                    break
                q = home + 0.5 * (q - home)
        else:
            # along d until a row reaches 0 (bisection), then place the family around it
            a, b = 0.0, 1.0
            while _panda_rows_max(cell, home + b * d, 0 * v) <= 0 and b < 8:
                b *= 2
            for _ in range(50):
                mid = 0.5 * (a + b)
                a, b = (mid, b) if _panda_rows_max(cell, home + mid * d, 0 * v) <= 0 else (a, mid)
            t = {"boundary": a, "outward": a - float(rng.choice([0.0, 1e-6, 1e-3])),
                 "outside": b + float(rng.choice([1e-8, 1e-3, 0.05, 0.3]))}[family]
            q = home + t * d
            if family == "outward":
                v = d * rng.uniform(0.3, 2.0)
    state = sf.JointState(q, v)
    if family == "inside" and rng.uniform() < 0.7:
        _scale_into_kernel(cell, state, rng)
    return state, u_nom


def draw_state(cell: Cell, family: str, rng):
    return (panda_state if cell.joint else cartesian_state)(cell, family, rng)


def describe_state(state, u_nom) -> str:
    if isinstance(state, sf.JointState):
        s = f"JointState(q={state.q.tolist()!r}, v={state.v.tolist()!r})"
    else:
        s = (f"CartesianState(position={state.position.tolist()!r}, quaternion={state.quaternion.tolist()!r}, "
             f"velocity={state.velocity.tolist()!r}, angular_velocity={state.angular_velocity.tolist()!r})")
    return f"{s}, u_nom={np.asarray(u_nom).tolist()!r}"


def reproducer(cell: Cell, state, u_nom) -> str:
    args = (cell.row_type, cell.law_name, cell.backend_name, cell.bounded)
    return f"cell {cell.name}: tests.fuzz_matrix.make_cell{args!r}.filt.step({describe_state(state, u_nom)})"


# --- the per-step invariants --------------------------------------------------------------------------------


@dataclass
class Tally:
    """What a run checked and what failed: counts per invariant, failures per (cell, invariant)."""

    checks: Counter = field(default_factory=Counter)
    failures: dict = field(default_factory=lambda: defaultdict(list))
    statuses: Counter = field(default_factory=Counter)
    steps: int = 0
    episodes: int = 0
    unbounded_episodes: int = 0  # episodes whose law/rows have no documented penetration bound (measured only)
    excluded_episodes: int = 0  # episodes with a step that did not realize the law (relaxed, ...): no bound
    worst_measured: dict = field(default_factory=dict)  # cell -> largest penetration where nothing is promised
    diverged: Counter = field(default_factory=Counter)  # cell -> episodes whose state left every finite range

    def fail(self, cell: Cell, invariant: str, message: str) -> str:
        self.failures[(cell.name, invariant)].append(message)
        return message

    def merge(self, other: Tally) -> None:
        self.checks.update(other.checks)
        self.statuses.update(other.statuses)
        for k, v in other.failures.items():
            self.failures[k].extend(v)
        self.diverged.update(other.diverged)
        self.steps += other.steps
        self.episodes += other.episodes
        self.unbounded_episodes += other.unbounded_episodes
        self.excluded_episodes += other.excluded_episodes
        for k, v in other.worst_measured.items():
            self.worst_measured[k] = max(v, self.worst_measured.get(k, 0.0))


def law_bound(cell: Cell, res) -> tuple:
    """The law evaluated independently on the step's rows: (LawResult, bound on every row)."""
    if cell.kernel is None:
        cons = cell.filt.constraints
        cell.kernel = cell.law.bind(cons.gamma, cons.relative_degree, T)
    _, _, hdot = cell.filt.enforced_rows()  # the law's rates (sampled on the rows the exact prediction models)
    out = cell.kernel.evaluate(res.h.copy(), hdot, res.z_nom.copy())
    return out, out.fill_bound().copy()


def check_step(cell: Cell, state, u_nom, res, tally: Tally, rows=None) -> list[str]:
    """Invariants 1, 2, 3 (deep), 5, 6, 7 on one step; returns the failures (also recorded in ``tally``)."""
    fails: list[str] = []
    tally.steps += 1
    status = res.status
    tally.statuses[str(status)] += 1
    where = reproducer(cell, state, u_nom)
    u = res.u
    # 7. finite
    tally.checks["finite"] += 1
    if not np.isfinite(u).all():
        fails.append(tally.fail(cell, "finite", f"[finite] u = {u.tolist()} (status {status}); {where}"))
        return fails
    # 6. detail
    tally.checks["detail"] += 1
    detail = res.detail
    if status in ("ok", "corrected"):
        if detail is not None:
            fails.append(tally.fail(cell, "detail", f"[detail] {status} with detail {detail!r}; {where}"))
    elif not (isinstance(detail, str) and detail.strip()):
        fails.append(tally.fail(cell, "detail", f"[detail] {status} without detail ({detail!r}); {where}"))
    # 2. bounds
    if status != "fallback" and cell.u_min is not None:
        tally.checks["bounds"] += 1
        miss = max(float((cell.u_min - u).max()), float((u - cell.u_max).max()))
        if miss > 1e-9:
            fails.append(tally.fail(cell, "bounds", f"[bounds] {status}: u leaves the input bounds by {miss:.3g} "
                                                    f"(u = {u.tolist()}); {where}"))
    if rows is None:
        rows = cell.filt.constraints.evaluate_state(cell.system, state)
    A, b, _ = cell.filt.enforced_rows()  # what the backend met (the rows, or the exact prediction's model)
    z = A @ u + b
    scale = 1e-9 * (np.abs(b) + np.abs(A) @ np.abs(u))  # round-off of z itself
    labels = cell.filt.labels
    # 1. met
    if status in ("ok", "corrected"):
        tally.checks["met"] += 1
        _, bound = law_bound(cell, res)
        active = res.active
        over_active = np.where(active, z - res.zhat - scale, -np.inf)
        over_guard = z - bound - scale
        if over_active.max() > TOL or over_guard.max() > TOL:
            i = int(np.argmax(np.maximum(over_active, over_guard)))
            fails.append(tally.fail(cell, "met", (
                f"[met] {status} but row {labels[i]} (active={bool(active[i])}) has z = {z[i]:.6g} > "
                f"{'zhat' if active[i] else 'guard'} {min(res.zhat[i], bound[i]):.6g} (by "
                f"{max(over_active[i], over_guard[i]):.3g}); {where}")))
    # 3. deep inside: ok and u == u_nom
    cons = cell.filt.constraints
    phi6 = invariance_function(res.h, res.hdot, cons.gamma, cons.relative_degree)
    within = cell.u_min is None or ((u_nom >= cell.u_min).all() and (u_nom <= cell.u_max).all())
    far = -0.25 * cell.sizes
    # and slow enough that no curved row's curvature can bring its face near within the braking room: a speed
    # V with V^2 <= |gamma| * distance (the sphere's centre zone is corrected for no pass with V^2 <= 2 |gamma|
    # (r - z), docs/laws.md); a fast tangential motion in a curved row is not "far from every face"
    twist = (cell.system.kinematics(state).twist if cell.joint else state.twist)
    slow = float(twist @ twist) <= float(np.min(np.abs(cons.gamma))) * float(np.min(-res.h))
    if (res.h <= far).all() and (phi6 <= far).all() and (res.phi <= far).all() and within and slow:
        tally.checks["deep"] += 1
        if status != "ok" or not np.array_equal(u, u_nom):
            i = int(np.argmax(np.abs(z - res.z_nom)))
            fails.append(tally.fail(cell, "deep", (
                f"[deep] deep inside (max h/size {float((res.h / cell.sizes).max()):.3g}) the step is {status} "
                f"with |u - u_nom| = {float(np.abs(u - u_nom).max()):.3g} (row {labels[i]}: z_nom "
                f"{res.z_nom[i]:.4g}, zhat {res.zhat[i]:.4g}, b {rows.b[i]:.4g}); {where}")))
    # 5. recovery (not for reduced-paper: the print keeps the nominal on violated rows with hdot <= 0,
    # docs/laws.md, "Recovery")
    if status == "recovering" and cell.law_name != "reduced-paper":
        fails += check_recovery(cell, res, rows, z, scale, tally, where)
    return fails


def check_recovery(cell: Cell, res, rows, z, scale, tally: Tally, where: str) -> list[str]:
    """Invariant 5 with ``linprog`` as the oracle (see the module docstring)."""
    fails = []
    law, bound = law_bound(cell, res)
    violated = law.violated
    held = ~violated & np.isfinite(bound)
    A, b, _ = cell.filt.enforced_rows()
    nu = A.shape[1]
    lo = cell.u_min if cell.u_min is not None else np.full(nu, -np.inf)
    hi = cell.u_max if cell.u_max is not None else np.full(nu, np.inf)
    box = [(None if not np.isfinite(a) else float(a), None if not np.isfinite(c) else float(c))
           for a, c in zip(lo, hi, strict=True)]
    reach = [v for v in np.flatnonzero(violated).tolist() if np.any(A[v])]
    if len(reach) >= 2:
        # several violated rows may pull against one another: the documented claim is about a command that gives
        # *every* violated row z_v <= max(bound_v, 0) at once (docs/backends.md, "Recovery"); without one, the
        # least squares of stage 1 may leave one of them above its target, and there is nothing to check
        target = np.array([max(0.0, float(res.zhat[v])) if np.isfinite(res.zhat[v]) else 0.0 for v in reach])
        A_ub = np.vstack([A[held], A[reach]])
        b_ub = np.concatenate([bound[held] - b[held], target - b[reach]])
        if not (np.isfinite(b_ub).all() and np.abs(A_ub).max() < 1e12 and np.abs(b_ub).max() < 1e12):
            return fails
        joint = linprog(np.zeros(nu), A_ub=A_ub, b_ub=b_ub, bounds=box, method="highs")
        if joint.status != 0:
            tally.checks["recovery"] += 1
            return fails
    for v in reach:
        A_ub = np.vstack([A[held], A[v][None]])
        b_ub = np.concatenate([bound[held] - b[held], [-b[v]]])
        if not (np.isfinite(b_ub).all() and np.abs(A_ub).max() < 1e12 and np.abs(b_ub).max() < 1e12):
            continue
        lp = linprog(A[v], A_ub=A_ub[:-1] if held.any() else None, b_ub=b_ub[:-1] if held.any() else None,
                     bounds=box, method="highs")
        if lp.status == 3:
            can = True
        elif lp.status == 0:
            can = lp.fun + b[v] <= -1e-6 * (1.0 + abs(b[v]))
            # the LP's own optimum meets the held rows: a command exists
            can = can and (A[held] @ lp.x + b[held] <= bound[held] + 1e-9).all()
        else:
            can = False  # the held rows alone cannot be met within the bounds: no claim
        tally.checks["recovery"] += 1
        limit = max(0.0, float(res.zhat[v])) if np.isfinite(res.zhat[v]) else 0.0
        # the QP's stage 2 raises a violated row's bound by its stage-1 excess plus RECOVERY_MARGIN (relative)
        # and stage 1 trades RECOVERY_WEIGHT |du| against the excess (docs/backends.md, "Recovery")
        margin = RECOVERY_MARGIN * (1.0 + abs(float(res.zhat[v]) - float(res.z_nom[v]))) if np.isfinite(res.zhat[v]) \
            else 0.0
        du = float(np.abs(res.u - res.u_nom).max())  # within the weight's effect (docs/backends.md, "Recovery")
        margin += 10.0 * RECOVERY_WEIGHT * (1.0 + du) * (1.0 + float(np.abs(A[v]).sum()))
        if cell.backend_name == "qp:osqp":  # OSQP: within its tolerance (docs/backends.md)
            margin += OSQP_RECOVERY_TOL * (1.0 + float(np.abs(A[v]) @ np.abs(res.u)) + abs(float(b[v])))
        if can and z[v] > limit + TOL + scale[v] + margin:
            fails.append(tally.fail(cell, "recovery", (
                f"[recovery] violated row {cell.filt.labels[v]} (h {res.h[v]:.4g}, hdot {res.hdot[v]:.4g}) is pushed "
                f"outward, z = {z[v]:.6g} > max(0, zhat {res.zhat[v]:.4g}), although a bounded command meets the held "
                f"rows with z = {lp.fun + b[v] if lp.status == 0 else -np.inf:.4g}; detail {res.detail!r}; {where}")))
    return fails


# --- episodes -----------------------------------------------------------------------------------------------


def nominal(cell: Cell, state, ref, push) -> np.ndarray:
    """A spring-damper towards ``ref`` plus the push (Cartesian: [accel, angular accel]; Panda: q_dd)."""
    if cell.joint:
        return -25.0 * (state.q - ref) - 10.0 * state.v + push
    p_ref, q_ref = ref
    from safetyfilter.rotations import quat_conjugate, quat_multiply

    err = quat_log(quat_multiply(state.quaternion, quat_conjugate(q_ref)))
    return np.concatenate([-25.0 * (state.position - p_ref) - 10.0 * state.velocity,
                           -25.0 * err - 10.0 * state.angular_velocity]) + push


def episode(cell: Cell, rng, steps: int, tally: Tally, start: str = "inside") -> list[str]:
    """Run ``steps`` steps from an admissible start (``inside``, scaled into the law's kernel) or from
    outside (``outside``, ``outward``: recovery), under random pushes; check every step and, from an
    admissible start, the penetration (invariant 4)."""
    fails: list[str] = []
    tally.episodes += 1
    state, _ = draw_state(cell, "inside" if start == "inside" else start, rng)
    if start == "inside":
        _scale_into_kernel(cell, state, rng)
        rows = cell.filt.constraints.evaluate_state(cell.system, state)
        cons = cell.filt.constraints
        if cell.law.evaluate(rows.h, rows.hdot, 0.0, cons.gamma, cons.relative_degree).phi.max() > 0:
            return fails  # could not place it in the kernel (rare): no admissible start
    x0 = describe_state(state, np.zeros(cell.filt.input_dim))
    if cell.joint:
        robot = cell.system
        ref = robot.q_home + _unit(rng, 7) * 0.1 if cell.row_type in ("panda-task", "panda-keepout") else \
            0.5 * (robot.position_lower + robot.position_upper)
        scale_push = robot.acceleration_limit * 0.8
    else:
        ref = (_inside_point(cell.base, rng) if cell.row_type != "cone" else np.zeros(3),
               _tilt(rng.uniform(0, CONE_MAX), rng)[0])
        scale_push = np.array([40.0] * 3 + [30.0] * 3)
    nu = cell.filt.input_dim
    cons = cell.filt.constraints
    m = cons.size
    H, HD, Z, B = (np.zeros((steps, m)) for _ in range(4))
    push = np.zeros(nu)
    realized = True
    for k in range(steps):
        twist = state.v if cell.joint else state.twist
        if not (np.isfinite(twist).all() and np.abs(twist).max() < 1e6):
            # the closed loop diverged (documented for the cone far outside without input bounds,
            # docs/limitations.md): counted, the episode ends (the filter refuses a non-finite state)
            tally.diverged[cell.name] += 1
            return fails
        if k % 50 == 0:
            push = rng.uniform(-1, 1, nu) * scale_push * rng.choice([0.0, 0.5, 1.0])
        u_nom = nominal(cell, state, ref, push)
        if cell.u_min is not None:
            u_nom = np.clip(u_nom, cell.u_min, cell.u_max)
        move(cell, k * T)  # (moving cells: the geometry where it is at this step)
        rows = cons.evaluate_state(cell.system, state)
        res = cell.filt.step(state, u_nom)
        step_fails = check_step(cell, state, u_nom, res, tally, rows=rows)
        if step_fails:
            fails += [f"{f} (episode step {k} from {x0})" for f in step_fails[:1]]
            return fails
        if res.status not in ("ok", "corrected", "recovering"):
            realized = False
        H[k], HD[k], Z[k], B[k] = rows.h, rows.hdot, rows.A @ res.u + rows.b, rows.b
        state = cell.system.step(state, res.u)
    if start != "inside":
        return fails
    pen = H.max(axis=0)
    if cell.law_name in BOUNDED_LAWS:
        if not realized:
            tally.excluded_episodes += 1
            return fails
        bound = penetration_bound(H, HD, Z, cons.gamma, T, curvature=B, relative_degree=cons.relative_degree)
        tally.checks["penetration"] += 1
        over = pen - bound
        if (over > 1e-12).any():
            i = int(np.argmax(over))
            fails.append(tally.fail(cell, "penetration", (
                f"[penetration] row {cell.filt.labels[i]} penetrates {pen[i]:.4g} > Euler bound {bound[i]:.4g} "
                f"({steps} steps from {x0}, first above the bound at step {int(np.argmax(H[:, i] > bound[i]))})")))
    elif cell.law_name == "discrete" or (cell.law_name in ("ecbf", "dcbf") and cell.row_type in LINEAR_ROWS):
        # the discrete law is exact in sampled time on every row (its exact prediction, docs/laws.md)
        if not realized:
            tally.excluded_episodes += 1
            return fails
        tally.checks["penetration"] += 1
        if (pen > 1e-12).any():
            i = int(np.argmax(pen))
            fails.append(tally.fail(cell, "penetration", (
                f"[penetration] row {cell.filt.labels[i]} penetrates {pen[i]:.4g} under {cell.law_name} "
                f"({steps} steps from {x0}, first at step {int(np.argmax(H[:, i] > 1e-12))})")))
    else:
        tally.unbounded_episodes += 1
        tally.worst_measured[cell.name] = max(tally.worst_measured.get(cell.name, 0.0), float(max(pen.max(), 0)))
    return fails


def summary(tally: Tally) -> str:
    """The figures of a run, for the closing note."""
    lines = [f"steps checked: {tally.steps}; episodes: {tally.episodes} (penetration checked in "
             f"{tally.checks['penetration']}, not promised by the docs in {tally.unbounded_episodes}, "
             f"excluded as the law was not realized in {tally.excluded_episodes})",
             "checks per invariant: " + ", ".join(f"{k} {tally.checks[k]}" for k in INVARIANTS),
             "statuses: " + ", ".join(f"{k} {v}" for k, v in sorted(tally.statuses.items()))]
    if tally.diverged:
        lines.append(f"diverged episodes: {sum(tally.diverged.values())} in {len(tally.diverged)} cells: "
                     + ", ".join(sorted(tally.diverged)))
    failing = sorted(tally.failures)
    lines.append(f"failing (cell, invariant): {len(failing)}")
    for cell, inv in failing:
        msgs = tally.failures[(cell, inv)]
        lines.append(f"  {cell} [{inv}] x{len(msgs)}: {msgs[0][:400]}")
    return "\n".join(lines)
