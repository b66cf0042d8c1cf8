"""The whole arm: spheres on the robot's links, kept clear of obstacles (:class:`ArmClearance`) and of each other
(:class:`SelfClearance`). Joint-space rows of relative degree 2 (``A = dh/dq``), see ``docs/whole-arm.md``."""

from __future__ import annotations

import itertools
import math

import numpy as np

from .._fixed import FixedParameters
from .._validation import as_vector, nonnegative, real_number, strict_keywords
from ..errors import ConfigurationError
from .base import Constraint
from .cartesian import LinearPositionConstraint, Sphere

_CENTRE = 1e-12
"""A distance below this (m) is a centre coincidence: the row's direction is chosen, not computed."""
_X = np.array([1.0, 0.0, 0.0])


def _lwa():
    import pinocchio as pin

    return pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@strict_keywords
class BodySpheres(FixedParameters):
    """Spheres attached to a robot's frames that cover its body: the geometry of :class:`ArmClearance` and
    :class:`SelfClearance`.

    Sphere ``i`` sits on the Pinocchio frame ``f_i`` at ``offset_i`` (in that frame) with radius ``r_i``. With
    the frame's pose ``(p_f, R_f)``, its LOCAL_WORLD_ALIGNED Jacobian ``J_f = [J_v; J_w]`` (6 x nv) and classical
    drift ``[a_f; alpha_f] = dJ_f v``, the sphere's centre, with ``r = R_f o``, has

    - position ``p = p_f + r``, Jacobian ``J_p = J_v - [r]x J_w`` (3 x nv), velocity ``pdot = J_p v``;
    - drift ``a_f + alpha_f x r + w x (w x r)`` with ``w = J_w v``: the centre's acceleration at ``q_dd = 0``.

    :meth:`panda` gives the Franka Panda's committed model (24 spheres that cover its collision meshes; see
    ``docs/whole-arm.md`` for how they were fitted).

    Parameters
    ----------
    robot : safetyfilter.Manipulator
        The robot the spheres are attached to.
    spheres : iterable of (str, array_like, float)
        ``(frame, offset, radius)``: a frame name of ``robot.model``, the offset (3,) in that frame (m), the
        radius (> 0, m).

    Attributes
    ----------
    robot : safetyfilter.Manipulator
        The robot.
    spheres : tuple of (str, numpy.ndarray, float)
        The spheres as given (offsets read-only).
    frame_ids : numpy.ndarray
        (n,) int64: each sphere's Pinocchio frame id.
    offsets : numpy.ndarray
        (n, 3): each sphere's offset in its frame (m).
    radii : numpy.ndarray
        (n,): the radii (m).
    links : tuple of str
        (n,): the frame name of each sphere (the link group of the per-link metrics).
    size : int
        ``n``, the number of spheres.

    Raises
    ------
    TypeError
        ``robot`` not a :class:`~safetyfilter.Manipulator`, or a sphere that is not a ``(frame, offset,
        radius)`` triple.
    ValueError
        No sphere, an unknown frame name (the message lists the model's body frames), an offset not (3,) or not
        finite, a radius not finite and > 0, or one sphere given twice.
    """

    _parameters = ("robot", "spheres", "frame_ids", "offsets", "radii", "links", "size")

    def __init__(self, robot, spheres):
        model = getattr(robot, "model", None)
        if not callable(getattr(robot, "joint_dofs", None)) or model is None:
            raise TypeError(f"robot must be a safetyfilter.Manipulator, got {type(robot).__name__}")
        items = list(spheres)
        if not items:
            raise ConfigurationError("spheres: give at least one (frame, offset, radius)")
        parsed, ids = [], []
        for k, item in enumerate(items):
            if not isinstance(item, (tuple, list)) or len(item) != 3:
                raise TypeError(f"spheres[{k}] must be a (frame, offset, radius) triple, got {item!r}")
            frame, offset, radius = item
            if not isinstance(frame, str) or not model.existFrame(frame):
                names = sorted({f.name for f in model.frames if f.name != "universe"})
                raise ConfigurationError(f"spheres[{k}]: frame {frame!r} is not a frame of the robot's model "
                                         f"{model.name!r}; frames: {', '.join(names)}")
            o = as_vector(offset, f"spheres[{k}]: offset", 3)
            r = real_number(radius, f"spheres[{k}]: radius", "a finite number > 0")
            if not (math.isfinite(r) and r > 0):
                raise ConfigurationError(f"spheres[{k}]: radius must be a finite number > 0, got {radius!r}")
            fid = model.getFrameId(frame)  # (a frame fixed in the world, as a base link's, is allowed: nothing
            # moves its spheres, A = 0 on their obstacle rows, and they matter in self pairs with moving links)
            if any(f == frame and np.array_equal(p, o) and q == float(r) for f, p, q in parsed):
                raise ConfigurationError(f"spheres[{k}]: {(frame, o.tolist(), float(r))} is given twice")
            o.flags.writeable = False
            parsed.append((frame, o, float(r)))
            ids.append(fid)
        self.robot = robot
        self.spheres = tuple(parsed)
        self.frame_ids = np.array(ids, dtype=np.int64)
        self.offsets = np.array([o for _, o, _ in parsed])
        self.radii = np.array([r for _, _, r in parsed])
        self.links = tuple(f for f, _, _ in parsed)
        self.size = len(parsed)
        self._setup()

    def _setup(self) -> None:
        """Derived arrays and the off-loop Pinocchio data (rebuilt by copies, never pickled)."""
        frames, fidx = np.unique(self.frame_ids, return_inverse=True)
        self._frames, self._fidx = [int(f) for f in frames], fidx.reshape(-1)
        self._data = self.robot.model.createData()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_data", None)
        return state

    def __setstate__(self, state: dict) -> None:
        super().__setstate__(state)
        self._setup()

    def __len__(self) -> int:
        return self.size

    def __repr__(self) -> str:
        return f"BodySpheres({self.robot.name!r}, spheres={self.size}, links={len(set(self.links))})"

    @classmethod
    def panda(cls, robot) -> BodySpheres:
        """The Franka Panda's body spheres (``safetyfilter.constraints.panda_spheres``), on ``robot``.

        24 spheres on ``panda_link0`` .. ``panda_link7`` and ``panda_hand`` (the fingers, locked closed as in
        :meth:`safetyfilter.Manipulator.panda`, are covered by the hand's spheres); every point of every face of
        the URDF's collision meshes and boxes lies inside a sphere of its link.

        Parameters
        ----------
        robot : safetyfilter.Manipulator
            A Panda (e.g. :meth:`safetyfilter.Manipulator.panda`, any base placement and controlled frame).

        Returns
        -------
        safetyfilter.BodySpheres

        Raises
        ------
        TypeError
            ``robot`` not a :class:`~safetyfilter.Manipulator`.
        ValueError
            ``robot``'s model is not the Panda's: a frame of the table is missing (named in the message), or
            the finger joints are not locked, or locked elsewhere than
            ``safetyfilter.systems.panda.LOCKED_JOINTS`` (the fit's).
        """
        from ..systems.panda import LOCKED_JOINTS
        from .panda_spheres import FINGER_OFFSETS, SPHERES

        model = getattr(robot, "model", None)
        if not callable(getattr(robot, "joint_dofs", None)) or model is None:
            raise TypeError(f"robot must be a safetyfilter.Manipulator, got {type(robot).__name__}")
        missing = sorted({f for f, _, _ in SPHERES if not model.existFrame(f)})
        if missing:
            raise ConfigurationError(f"BodySpheres.panda: the robot's model {model.name!r} is not the Panda's: it has "
                                     f"no frame {', '.join(missing)}; build it with safetyfilter.Manipulator.panda()")
        if model.existJointName("panda_finger_joint1") or model.existJointName("panda_finger_joint2"):
            raise ConfigurationError("BodySpheres.panda: the fingers' spheres are fitted with the finger joints locked "
                                     "(closed), as safetyfilter.Manipulator.panda() builds the robot; this model "
                                     "has them free")
        hand = model.frames[model.getFrameId("panda_hand")].placement
        for name, expected in FINGER_OFFSETS.items():
            at = (hand.inverse() * model.frames[model.getFrameId(name)].placement).translation \
                if model.existFrame(name) else np.full(3, np.nan)
            if not np.abs(at - np.asarray(expected)).max() <= 1e-6:
                locked = ", ".join(f"{j} = {v:g}" for j, v in LOCKED_JOINTS.items())
                raise ConfigurationError(f"BodySpheres.panda: the fingers' spheres are fitted with the finger joints "
                                         f"locked at {locked} (m), as safetyfilter.Manipulator.panda() builds the "
                                         f"robot; in this model {name} is at {np.round(at, 6).tolist()} in "
                                         f"panda_hand's frame, not {list(expected)}: lock the fingers there")
        return cls(robot, SPHERES)

    def positions(self, q) -> np.ndarray:
        """The spheres' world centres at ``q``, or at each row of ``q`` (N, nq) (a copy; off the control loop).

        One forward-kinematics pass per configuration, every sphere from it: the centres are, bit for bit, the
        ones a step at that configuration computes (:meth:`kinematics`).

        Parameters
        ----------
        q : array_like
            A configuration (nq,) or configurations (N, nq).

        Returns
        -------
        numpy.ndarray
            (n, 3) centres (m), or (N, n, 3).

        Raises
        ------
        ValueError
            ``q`` not (nq,) or (N, nq), or not finite.
        """
        import pinocchio as pin

        Q = np.asarray(q, dtype=float)
        if Q.ndim != 2:
            q = as_vector(q, "q", self.robot.nq)
            pin.forwardKinematics(self.robot.model, self._data, q)
            return self._centres(self.robot.model, self._data)
        if Q.shape[1] != self.robot.nq or not np.isfinite(Q).all():
            raise ConfigurationError(f"q must be (nq,) or (N, nq) = (N, {self.robot.nq}) finite configurations, got "
                                     f"shape {Q.shape}" + ("" if Q.shape[1:] != (self.robot.nq,) else " with NaN/inf"))
        model, data, frames = self.robot.model, self._data, self._frames
        R, t = np.empty((Q.shape[0], len(frames), 3, 3)), np.empty((Q.shape[0], len(frames), 3))
        for k in range(Q.shape[0]):  # the frames' placements per state; the centres at once
            pin.forwardKinematics(model, data, Q[k])
            for f, fid in enumerate(frames):
                M = pin.updateFramePlacement(model, data, fid)
                R[k, f], t[k, f] = M.rotation, M.translation
        return t[:, self._fidx] + np.einsum("knij,nj->kni", R[:, self._fidx], self.offsets)

    def _centres(self, model, data) -> np.ndarray:
        import pinocchio as pin

        R, t = np.empty((len(self._frames), 3, 3)), np.empty((len(self._frames), 3))
        for k, fid in enumerate(self._frames):
            M = pin.updateFramePlacement(model, data, fid)
            R[k], t[k] = M.rotation, M.translation
        # (the same einsum as kinematics: the centres are the step's to the last bit)
        return t[self._fidx] + np.einsum("nij,nj->ni", R[self._fidx], self.offsets)

    def kinematics(self, model, data, v: np.ndarray, out: dict | None = None) -> dict:
        """The spheres' point kinematics on a step's Pinocchio data (see the class docstring).

        ``data`` must hold this step's joint placements, Jacobians and their time variation
        (``computeJointJacobiansTimeVariation``, as a :class:`~safetyfilter.Manipulator`'s kinematics computes);
        each distinct frame is evaluated once.

        Parameters
        ----------
        model : pinocchio.Model
            The robot's model.
        data : pinocchio.Data
            This step's data.
        v : numpy.ndarray
            The joint velocity (nv,).
        out : dict, optional
            The buffers of a previous call, to write into.

        Returns
        -------
        dict
            ``p`` (n, 3) centres, ``J`` (n, 3, nv) their Jacobians, ``pdot`` (n, 3) velocities, ``drift`` (n, 3)
            accelerations at ``q_dd = 0``.
        """
        import pinocchio as pin

        lwa = _lwa()
        nf, nv, idx = len(self._frames), model.nv, self._fidx
        if out is None or out["J"].shape[2] != nv:
            n = self.size
            out = {"p": np.empty((n, 3)), "J": np.empty((n, 3, nv)), "pdot": np.empty((n, 3)),
                   "drift": np.empty((n, 3)), "_R": np.empty((nf, 3, 3)), "_t": np.empty((nf, 3)),
                   "_J": np.empty((nf, 6, nv)), "_a": np.empty((nf, 6))}
        R, t, J6, a6 = out["_R"], out["_t"], out["_J"], out["_a"]
        for k, fid in enumerate(self._frames):
            M = pin.updateFramePlacement(model, data, fid)
            R[k], t[k] = M.rotation, M.translation
            J6[k] = pin.getFrameJacobian(model, data, fid, lwa)
            a6[k] = pin.getFrameJacobianTimeVariation(model, data, fid, lwa) @ v
        r = np.einsum("nij,nj->ni", R[idx], self.offsets)
        np.add(t[idx], r, out=out["p"])
        Jv, Jw = J6[idx, :3], J6[idx, 3:]
        # [r]x Jw, column by column: r x Jw[:, j] (written out: numpy's cross is ten times slower on these sizes)
        np.subtract(Jv, _cross(r[:, :, None], Jw), out=out["J"])
        np.einsum("nij,j->ni", out["J"], v, out=out["pdot"])
        w = (J6[:, 3:] @ v)[idx]
        acc, alpha = a6[idx, :3], a6[idx, 3:]
        out["drift"][...] = acc + _cross(alpha, r) + _cross(w, _cross(w, r))
        return out


@strict_keywords
class BoxObstacle(FixedParameters):
    """An axis-aligned box the whole arm keeps out of (a shelf, a bin, another robot's base): an obstacle of
    :class:`ArmClearance`, not a constraint of its own.

    The box is ``lower <= x <= upper`` in world coordinates (finite, ``lower < upper`` on every axis). It moves
    rigidly: ``velocity`` and ``acceleration`` (3,) are the box's (both corners') at the step, zero by default;
    at a pose ``t`` seconds after the step (the discrete law's prediction) its corners are ``lower + t v + t^2 /
    2 a`` (and ``upper`` likewise), moving at ``v + t a``. The library does not advance the box between steps:
    :meth:`update` puts it where it is at the step. :class:`ArmClearance` evaluates its rows at the predicted
    times on every law (both engines), so an acceleration may be given to a box built still.

    Parameters
    ----------
    lower, upper : array_like
        The corners (3,), metres: finite, ``lower < upper`` on every axis.
    name : str
        The obstacle's name (the rows' labels: ``"<arm name>.<name>.out.<sphere index>"``).
    velocity, acceleration : array_like, optional
        The box's velocity (m/s) and acceleration (m/s^2) at the step, (3,); default zero.

    Attributes
    ----------
    lower : numpy.ndarray
        (3,) read-only: the lower corner now (:meth:`update` writes the arrays in place: every filter built on
        the box reads them on its next step).
    upper : numpy.ndarray
        (3,) read-only: the upper corner now.
    velocity : numpy.ndarray
        (3,) read-only: the box's velocity now (m/s).
    acceleration : numpy.ndarray
        (3,) read-only: the box's acceleration now (m/s^2).
    name : str
        The name.
    labels : tuple of str
        ``("<name>.out",)``: the one row label an :class:`ArmClearance` repeats for every sphere.
    size : int
        1 (one row per body sphere).

    Raises
    ------
    ValueError
        A corner or rate that is not real numbers, not (3,) or not finite, ``lower >= upper`` on an axis
        (named), or an empty or non-string ``name``.
    """

    _parameters = ("lower", "upper", "velocity", "acceleration", "name")
    size = 1

    def __init__(self, lower, upper, name: str = "box", *, velocity=None, acceleration=None):
        _check_name(name)
        lo, up = _box_corners(name, lower, upper)
        self.name = name
        self.lower, self.upper = lo, up
        self.velocity = np.zeros(3) if velocity is None else _box_rate(name, velocity, "velocity")
        self.acceleration = np.zeros(3) if acceleration is None else _box_rate(name, acceleration, "acceleration")

    @property
    def labels(self) -> tuple[str]:
        """``("<name>.out",)`` (see the class docstring)."""
        return (f"{self.name}.out",)

    def __repr__(self) -> str:
        return f"BoxObstacle({self.lower.tolist()}, {self.upper.tolist()}, name={self.name!r})"

    @strict_keywords
    def update(self, *, lower=None, upper=None, velocity=None, acceleration=None) -> None:
        """Move the box between steps: new corners and/or its velocity and acceleration, written in place.

        Every filter built on this box (both engines) reads the new values on its next step; copies and pickles
        are independent and keep theirs. A keyword not given keeps its value, except that new corners (``lower``
        or ``upper``) without ``velocity``/``acceleration`` set those to zero: a box given a new place without
        its motion is taken as still from then on (not extrapolated), as :meth:`safetyfilter.Sphere.update`.

        Parameters
        ----------
        lower, upper : array_like, optional
            The new corners (3,) (one given: the other kept), validated as in the constructor.
        velocity, acceleration : array_like, optional
            The box's velocity and acceleration (3,).

        Raises
        ------
        ValueError
            A value the constructor refuses (its messages); nothing is written then.
        """
        name = self.name
        new = lower is not None or upper is not None
        if new:
            lo, up = _box_corners(name, self.lower if lower is None else lower,
                                  self.upper if upper is None else upper)
        still = np.zeros(3) if new else None  # new corners without their motion: still (the rule above)
        vel = still if velocity is None else _box_rate(name, velocity, "velocity")
        acc = still if acceleration is None else _box_rate(name, acceleration, "acceleration")
        if new:
            self._write(lower=lo, upper=up)
        if vel is not None:
            self._write(velocity=vel)
        if acc is not None:
            self._write(acceleration=acc)


def _box_corners(name: str, lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """A keep-out box's corners (3,), finite, ``lower < upper`` on every axis."""
    lo = np.ascontiguousarray(as_vector(lower, f"{name}: lower", 3))
    up = np.ascontiguousarray(as_vector(upper, f"{name}: upper", 3))
    if not (lo < up).all():
        bad = [ax for ax, a, b in zip("xyz", lo, up, strict=True) if not a < b]
        raise ConfigurationError(f"{name}: lower must be < upper on every axis (a box with volume), not on axis "
                                 f"{', '.join(bad)} (lower={lo.tolist()}, upper={up.tolist()})")
    return lo, up


def _box_rate(name: str, value, what: str) -> np.ndarray:
    """A keep-out box's velocity or acceleration: (3,), finite (the box moves rigidly)."""
    return np.ascontiguousarray(as_vector(value, f"{name}: {what}", 3))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` along axis 1 of (n, 3, ...) arrays (broadcast)."""
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    bx, by, bz = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=1)


def _distance_rows(delta, ddelta, J, drift_rel, sign: float, h_off, h, hdot, A, b) -> None:
    """Rows ``h = sign (rho - h_off)`` of distances ``rho = |delta|`` (keep-in: sign +1; keep-out: -1, with
    ``h = h_off' - rho`` written as ``-(rho - h_off')``). ``delta``, ``ddelta``, ``drift_rel`` (m, 3): the relative
    position, velocity and acceleration at ``q_dd = 0``; ``J`` (m, 3, nv) the relative position's Jacobian.

    At a centre coincidence (``rho < 1e-12``) the direction is the relative velocity's, at rest world x, and the
    curvature term is 0 (as the keep-out :class:`~safetyfilter.Sphere` does)."""
    rho = np.sqrt(np.einsum("ij,ij->i", delta, delta))
    safe = rho >= _CENTRE
    inv = np.divide(1.0, rho, out=np.zeros_like(rho), where=safe)
    n = delta * inv[:, None]
    if not safe.all():
        for i in np.flatnonzero(~safe):
            sp = float(np.sqrt(ddelta[i] @ ddelta[i]))
            n[i] = ddelta[i] / sp if sp > 0.0 else _X
    nd = np.einsum("ij,ij->i", n, ddelta)
    dd = np.einsum("ij,ij->i", ddelta, ddelta)
    np.multiply(rho - h_off, sign, out=h)
    np.multiply(nd, sign, out=hdot)
    np.einsum("ni,nij->nj", n, J, out=A)
    A *= sign
    curv = (dd - nd * nd) * inv
    np.multiply(np.einsum("ij,ij->i", n, drift_rel) + curv, sign, out=b)


_FACE_TIE = 1e-12
"""Faces whose gap is within this (m) of the smallest are a tie: the first in the order x-, x+, y-, y+, z-, z+
is taken (a round-off of the centre cannot change the face, so both engines take the same one)."""
_FACES = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0],
                   [0.0, 0.0, 1.0]])


def _box_distance(P: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple:
    """The signed distance ``sd`` of the points ``P`` (n, 3) to the box ``[lo, hi]``, the offsets ``e = p -
    clamp(p)``, their lengths ``d`` and the chosen face (index into ``_FACES``) of each point (the one rule of
    :class:`ArmClearance`'s docstring)."""
    e = P - np.minimum(np.maximum(P, lo), hi)
    d = np.sqrt(np.einsum("ij,ij->i", e, e))
    gaps = np.stack([P - lo, hi - P], axis=2).reshape(-1, 6)  # x-, x+, y-, y+, z-, z+
    least = gaps.min(axis=1)
    face = np.argmax(gaps <= (least + _FACE_TIE)[:, None], axis=1)  # the first face within the tie band
    sd = np.where(d > 0.0, d, -least)
    return sd, e, d, face


def _box_rows(P, dd, J, drift_rel, pad, lo, hi, h, hdot, A, b) -> None:
    """Keep-out rows ``h = pad - sd(p)`` of the box ``[lo, hi]`` (``dd`` the velocity relative to the box,
    ``drift_rel`` the drift minus the box's acceleration); see :class:`ArmClearance`."""
    sd, e, d, face = _box_distance(P, lo, hi)
    smooth = d >= _CENTRE
    inv = np.divide(1.0, d, out=np.zeros_like(d), where=smooth)
    n = np.where(smooth[:, None], e * inv[:, None], _FACES[face])
    nd = np.einsum("ij,ij->i", n, dd)
    # dd^T (D - n n^T) dd / d, D the axes where the point is outside the slab (0 on a face, inside, at d < 1e-12)
    out_dd = np.einsum("ij,ij->i", np.where(e != 0.0, dd, 0.0), dd)
    curv = (out_dd - nd * nd) * inv
    np.subtract(pad, sd, out=h)
    np.negative(nd, out=hdot)
    np.einsum("ni,nij->nj", n, J, out=A)
    np.negative(A, out=A)
    np.negative(np.einsum("ij,ij->i", n, drift_rel) + curv, out=b)


def _obstacle_motion(obs, attr: str, shape) -> np.ndarray:
    """A moving obstacle's live rate (``velocity``/``acceleration``, ``d_velocity``/``d_acceleration``), or
    zeros for geometry without it."""
    val = getattr(obs, attr, None)
    return np.zeros(shape) if val is None else val


class _BodyRows(Constraint):
    """Shared machinery of the body rows: joint space, relative degree 2, the spheres' kinematics per step."""

    space = "joint"
    exact_prediction = True
    """The discrete law's exact prediction evaluates these rows at the predicted configurations (they are
    nonlinear in ``q``): see :mod:`safetyfilter.prediction`."""
    _parameters = ("body", "margin")

    def __init__(self, body, size, gamma, labels, name, margin, violation_tol):
        if not isinstance(body, BodySpheres):
            raise TypeError(f"{name}: body must be a safetyfilter.BodySpheres, got {type(body).__name__}")
        self.body = body
        self.margin = nonnegative(margin, f"{name}: margin")
        super().__init__(size, gamma, 2, labels, name, violation_tol)
        self._setup()

    def _setup(self) -> None:
        self._kin = None
        self._checked = None  # the model the frame ids were checked on

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_kin", None)
        state.pop("_checked", None)
        return state

    def __setstate__(self, state: dict) -> None:
        super().__setstate__(state)
        self._setup()

    def prepare(self, A: np.ndarray, b: np.ndarray) -> None:
        """Check that the rows fit the system (``nu`` = the body's robot's ``nv``).

        Parameters
        ----------
        A : numpy.ndarray
            The constraint's view (size, nu) of the gradient buffer.
        b : numpy.ndarray
            Its view (size,) of the drift buffer.

        Raises
        ------
        ValueError
            ``nu`` differs from the body's robot's ``nv``.
        """
        if A.shape[1] != self.body.robot.nv:
            raise ConfigurationError(f"{self.name}: the body's robot has nv = {self.body.robot.nv} joints but the "
                                     f"system has {A.shape[1]} inputs: build the filter on the body's robot")

    def _spheres(self, kin) -> dict:
        model, data = getattr(kin, "model", None), getattr(kin, "data", None)
        if model is None or data is None:
            raise ConfigurationError(f"{self.name}: body rows need a manipulator's kinematics (FrameKinematics with "
                                     "model and data), as safetyfilter.Manipulator computes")
        if self._checked is not model:
            self._check_model(model)
        self._kin = self.body.kinematics(model, data, kin.qd, self._kin)
        return self._kin

    def _check_model(self, model) -> None:
        # the very model (a copy or a pickle of the robot compares equal): a robot placed elsewhere, with other
        # joints locked or other frames would put the spheres where the body's robot (value_at, positions) does not
        robot = self.body.robot.model
        if not (model is robot or model == robot):
            raise ConfigurationError(f"{self.name}: the system's model {model.name!r} is not the body's robot's "
                                     f"{robot.name!r} ({_model_difference(model, robot)}; the models must be equal, "
                                     "exactly): build the body on the filter's robot, BodySpheres(robot, ...) or "
                                     "BodySpheres.panda(robot)")
        self._checked = model

    def value(self, position, rotation) -> np.ndarray:
        """Not defined: body rows are functions of the joint configuration; see :meth:`value_at`.

        Parameters
        ----------
        position : array_like
            A frame position (3,) (unused).
        rotation : array_like
            A frame rotation matrix (3, 3) (unused).

        Returns
        -------
        numpy.ndarray
            Never returns.

        Raises
        ------
        TypeError
            Always.
        """
        raise TypeError(f"{self.name}: body rows have no value at a frame pose; evaluate them at a configuration "
                        "with value_at(q)")

    def value_at(self, q) -> np.ndarray:
        """``h`` at the configuration ``q``, or at each row of ``q`` (N, nq) (for metrics; off the control loop).

        With the obstacles where they are now. One forward-kinematics pass per configuration, every row from it in
        array operations; each value is, bit for bit, the ``h`` of a step of the numpy engine at that
        configuration (the same operations in the same order).

        Parameters
        ----------
        q : array_like
            A configuration (nq,) or configurations (N, nq).

        Returns
        -------
        numpy.ndarray
            ``h`` (size,), or (N, size).

        Raises
        ------
        ValueError
            ``q`` not (nq,) or (N, nq), or not finite.
        """
        return self._values(self.body.positions(q))

    def _values(self, P: np.ndarray) -> np.ndarray:
        """``h`` (..., size) at the sphere centres ``P`` (..., n, 3) of this body."""
        raise NotImplementedError


def _distances(delta: np.ndarray) -> np.ndarray:
    """``|delta|`` along the last axis, as :func:`_distance_rows` computes it (bit for bit)."""
    return np.sqrt(np.einsum("...j,...j->...", delta, delta))


@strict_keywords
class ArmClearance(_BodyRows):
    """Every body sphere kept clear of obstacles: rows ``h <= 0`` in joint space (relative degree 2).

    Each obstacle describes the set a *point* would have to stay in (or out of); the rows apply it
    to each body sphere ``i`` (centre ``p_i``, radius ``r_i``) shrunk by ``r_i + margin``:

    - :class:`~safetyfilter.Sphere` ``keep="out"`` (balls of centre ``c_k``, radius ``R_k``):
      ``h = (R_k + r_i + margin) - |p_i - c_k|``;
    - :class:`~safetyfilter.Sphere` ``keep="in"`` (a workspace ball): ``h = |p_i - c_k| - (R_k - r_i - margin)``
      (the plain distance, without the point row's centre zone);
    - :class:`~safetyfilter.HalfSpace` and :class:`~safetyfilter.CartesianBox` rows ``s . p <= d`` (e.g. a
      table, or a workcell the spheres stay inside): ``h = s . p_i + (r_i + margin) |s| - d``;
    - :class:`~safetyfilter.BoxObstacle` (a box ``[lo, hi]`` to keep out of: a shelf, a bin): one row per
      sphere, ``h = (r_i + margin) - sd(p_i)``, ``sd`` the signed distance to the box (below).

    With ``delta = p_i - c``, ``rho = |delta|``, ``n = delta / rho`` and ``ddelta = pdot_i - cdot``, a keep-out
    row has ``hdot = -n . ddelta``, ``A = -n^T J_p`` and ``b = -n . (drift_p - cddot) - (|ddelta|^2 -
    (n . ddelta)^2) / rho`` (keep-in: the opposite signs); a linear row ``hdot = s . pdot_i - ddot``, ``A = s^T
    J_p``, ``b = s . drift_p - dddot``. ``J_p`` and ``drift_p`` are the sphere's point kinematics
    (:class:`BodySpheres`); moving obstacles are read live each step (a sphere's ``velocity`` and
    ``acceleration``, a linear row's ``d_velocity`` and ``d_acceleration``, a box's ``velocity`` and
    ``acceleration``; geometry without them is still); at a
    pose the discrete law's prediction evaluates ``t`` seconds ahead, the geometry is taken at
    ``c + t c' + t^2 / 2 c''`` (exact for a constant acceleration over the two predicted steps).
    At a centre coincidence (``rho < 1e-12``) ``n`` is the relative velocity's direction, at rest world x, and the
    curvature term 0: the rows stay finite.

    **Keep-out boxes.** With ``q = clamp(p, lo, hi)``, ``e = p - q`` and ``d = |e|``, the signed distance is
    ``sd = d`` outside the box and ``sd = -min_k min(p_k - lo_k, hi_k - p_k)`` inside (minus the depth below the
    nearest face). Its gradient ``n`` is ``e / d`` outside and, inside, the outward normal of the nearest face;
    its Hessian is ``(D - n n^T) / d`` outside, with ``D`` the diagonal of the axes on which ``p`` is outside the
    box's slab (0 in a face's region, a cylinder's about an edge, a point's about a corner), and 0 inside. With
    the velocity relative to the box ``dd = pdot_i - v_box``: ``hdot = -n . dd``, ``A = -n^T J_p``, ``b = -n .
    (drift_p - a_box) - dd^T (D - n n^T) dd / d``. Where ``d < 1e-12`` (a centre on the surface, or inside)
    ``n`` is the outward normal of the nearest face and the curvature term 0; faces whose gaps are within
    1e-12 m of the smallest are a tie, given to the first in the order x-, x+, y-, y+, z-, z+ (both engines).

    Rows are obstacle-row-major: for each obstacle (in order) and each of its rows, every sphere; labels
    ``"<name>.<obstacle name>.<obstacle row label>.<sphere index>"``. The obstacles' own ``gamma`` and
    ``violation_tol`` are not used: give them here.

    Parameters
    ----------
    body : safetyfilter.BodySpheres
        The spheres.
    obstacles : safetyfilter.Constraint, safetyfilter.BoxObstacle or iterable
        :class:`~safetyfilter.Sphere`, :class:`~safetyfilter.HalfSpace`, :class:`~safetyfilter.CartesianBox` or
        :class:`~safetyfilter.BoxObstacle`, with distinct names.
    gamma : float or array_like
        The braking every row may count on (< 0, m/s^2 along the row's normal), a scalar or one per row.
    margin : float
        Extra clearance (>= 0, m) added to every sphere's radius.
    name : str
        The prefix of the rows' labels.
    violation_tol : float or array_like, optional
        How far above 0 a row's ``h`` may be and still count as inside (m), scalar or per row; default 1e-9.

    Raises
    ------
    TypeError
        ``body`` not a :class:`BodySpheres`, or an obstacle of another type (the valid ones are named).
    ValueError
        No obstacle, two with one name, a keep-in ball smaller than a sphere plus the margin (``R_k - r_i -
        margin <= 0``), a negative or non-finite ``margin``, or a bad ``gamma``.
    """

    _parameters = ("obstacles",)

    def __init__(self, body, obstacles, gamma, margin=0.0, name: str = "arm", *, violation_tol=None):
        _check_name(name)
        if isinstance(obstacles, (Constraint, BoxObstacle)):
            obstacles = [obstacles]
        try:
            obstacles = tuple(obstacles)
        except TypeError:
            raise TypeError(f"{name}: obstacles must be a Sphere, HalfSpace, CartesianBox or BoxObstacle, or an "
                            f"iterable of them, got {type(obstacles).__name__}") from None
        if not obstacles:
            raise ConfigurationError(f"{name}: obstacles: give at least one Sphere, HalfSpace, CartesianBox or "
                                     "BoxObstacle")
        for k, obs in enumerate(obstacles):
            if not isinstance(obs, (Sphere, LinearPositionConstraint, BoxObstacle)):
                raise TypeError(f"{name}: obstacles[{k}] must be a safetyfilter.Sphere, HalfSpace, CartesianBox or "
                                f"BoxObstacle, got {type(obs).__name__}")
        names = [o.name for o in obstacles]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigurationError(f"{name}: obstacles: names must be unique (they label the rows), repeated: {dup}")
        if not isinstance(body, BodySpheres):
            raise TypeError(f"{name}: body must be a safetyfilter.BodySpheres, got {type(body).__name__}")
        m = nonnegative(margin, f"{name}: margin")
        for obs in obstacles:
            if isinstance(obs, Sphere) and obs.keep == "in":
                room = obs.radius[:, None] - body.radii[None, :] - m
                if (room <= 0).any():
                    k, i = np.argwhere(room <= 0)[0]
                    raise ConfigurationError(
                        f"{name}: obstacles {obs.name!r}: keep-in ball {k} (radius {obs.radius[k]:g} m) has no room "
                        f"for body sphere {i} (radius {body.radii[i]:g} m) with margin {m:g} m")
        n = body.size
        labels = [f"{obs.name}.{lab[len(obs.name) + 1:]}.{i}" for obs in obstacles for lab in obs.labels
                  for i in range(n)]
        self.obstacles = obstacles
        super().__init__(body, len(labels), gamma, labels, name, margin, violation_tol)

    def evaluate(self, kin, h, hdot, A, b) -> None:
        """Write the rows at this step's kinematics (see the class docstring).

        Parameters
        ----------
        kin : safetyfilter.systems.FrameKinematics
            A manipulator's kinematics of this step (reads ``model``, ``data``, ``qd``).
        h, hdot : numpy.ndarray
            Views (size,).
        A : numpy.ndarray
            View (size, nv).
        b : numpy.ndarray
            View (size,).
        """
        s = self._spheres(kin)
        p, J, pdot, drift = s["p"], s["J"], s["pdot"], s["drift"]
        n, nv = self.body.size, J.shape[2]
        pad = self.body.radii + self.margin
        # at a predicted pose (kin.ahead = t seconds after the step) moving geometry is where its motion takes it:
        # c + t c' + t^2 / 2 c'', moving at c' + t c'' (as the frame's own rows, constraints/cartesian.py)
        t = float(getattr(kin, "ahead", 0.0))
        start = 0
        for obs in self.obstacles:
            k = obs.size
            sl = slice(start, start + k * n)
            start += k * n
            if isinstance(obs, Sphere):
                cv = _obstacle_motion(obs, "velocity", obs.center.shape)
                ca = _obstacle_motion(obs, "acceleration", obs.center.shape)
                c = obs.center if t == 0.0 else obs.center + t * cv + (0.5 * t * t) * ca
                if t != 0.0:
                    cv = cv + t * ca
                delta = (p[None] - c[:, None]).reshape(-1, 3)
                dd = (pdot[None] - cv[:, None]).reshape(-1, 3)
                dr = (drift[None] - ca[:, None]).reshape(-1, 3)
                Jr = np.broadcast_to(J[None], (k, n, 3, nv)).reshape(-1, 3, nv)
                if obs.keep == "out":
                    off = (obs.radius[:, None] + pad[None]).reshape(-1)
                    _distance_rows(delta, dd, Jr, dr, -1.0, off, h[sl], hdot[sl], A[sl], b[sl])
                else:
                    off = (obs.radius[:, None] - pad[None]).reshape(-1)
                    _distance_rows(delta, dd, Jr, dr, 1.0, off, h[sl], hdot[sl], A[sl], b[sl])
            elif isinstance(obs, BoxObstacle):
                bv, ba = obs.velocity, obs.acceleration
                lo, hi = obs.lower, obs.upper
                if t != 0.0:
                    lo = lo + t * bv + (0.5 * t * t) * ba
                    hi = hi + t * bv + (0.5 * t * t) * ba
                    bv = bv + t * ba
                _box_rows(p, pdot - bv, J, drift - ba, pad, lo, hi, h[sl], hdot[sl], A[sl], b[sl])
            else:
                S = obs.S
                dv = _obstacle_motion(obs, "d_velocity", obs.d.shape)
                da = _obstacle_motion(obs, "d_acceleration", obs.d.shape)
                norm = np.sqrt(np.einsum("ij,ij->i", S, S))
                d = obs.d if t == 0.0 else obs.d + t * dv + (0.5 * t * t) * da
                if t != 0.0:
                    dv = dv + t * da
                h[sl] = (S @ p.T + norm[:, None] * pad[None] - d[:, None]).reshape(-1)
                hdot[sl] = (S @ pdot.T - dv[:, None]).reshape(-1)
                A[sl] = np.einsum("ki,nij->knj", S, J).reshape(-1, nv)
                b[sl] = (S @ drift.T - da[:, None]).reshape(-1)

    def _values(self, P: np.ndarray) -> np.ndarray:
        # the operations of evaluate at t = 0 (h = sign (rho - off); a plane's S @ p.T + |s| pad - d), over any
        # leading axes of P: the values are the step's to the last bit
        pad = self.body.radii + self.margin
        lead = P.shape[:-2]
        out = []
        for obs in self.obstacles:
            if isinstance(obs, Sphere):
                rho = _distances(P[..., None, :, :] - obs.center[:, None])
                out_ = obs.keep == "out"
                sign = -1.0 if out_ else 1.0
                off = obs.radius[:, None] + pad[None] if out_ else obs.radius[:, None] - pad[None]
                out.append(((rho - off) * sign).reshape(*lead, -1))
            elif isinstance(obs, BoxObstacle):
                sd = _box_distance(P.reshape(-1, 3), obs.lower, obs.upper)[0]
                out.append(pad - sd.reshape(*lead, -1))
            else:
                norm = np.sqrt(np.einsum("ij,ij->i", obs.S, obs.S))
                out.append((obs.S @ np.swapaxes(P, -1, -2) + norm[:, None] * pad[None]
                            - obs.d[:, None]).reshape(*lead, -1))
        return np.concatenate(out, axis=-1)


@strict_keywords
class SelfClearance(_BodyRows):
    """Pairs of body spheres kept apart: ``h = (r_i + r_j + margin) - |p_i - p_j|`` per pair, in joint space.

    With ``delta = p_i - p_j``, ``ddelta = pdot_i - pdot_j``, ``J = J_pi - J_pj`` and the relative drift
    ``drift_pi - drift_pj``, each row is the keep-out distance row of :class:`ArmClearance` (same rates, same
    rule at a centre coincidence). Labels ``"<name>.<i>-<j>"``.

    ``pairs`` default :meth:`default_pairs`: the spheres on links that are not adjacent in the kinematic tree,
    without the pairs that overlap at the robot's home configuration.

    Parameters
    ----------
    body : safetyfilter.BodySpheres
        The spheres.
    gamma : float or array_like
        The braking every row may count on (< 0, m/s^2), a scalar or one per pair.
    margin : float
        Extra clearance (>= 0, m) between the two spheres of a pair.
    pairs : array_like of int, optional
        (P, 2) sphere indices; default :meth:`default_pairs` (with this ``margin``).
    name : str
        The prefix of the rows' labels.
    violation_tol : float or array_like, optional
        How far above 0 a row's ``h`` may be and still count as inside (m), scalar or per row; default 1e-9.

    Attributes
    ----------
    pairs : numpy.ndarray
        (P, 2) int64, read-only: the pairs, one per row.

    Raises
    ------
    TypeError
        ``body`` not a :class:`BodySpheres`.
    ValueError
        ``pairs`` not (P, 2) integers, an index out of range, a pair ``(i, i)``, a pair given twice (in either
        order), no pair at all, a bad ``margin`` or ``gamma``.
    """

    _parameters = ("pairs",)

    def __init__(self, body, gamma, margin=0.0, pairs=None, name: str = "self", *, violation_tol=None):
        _check_name(name)
        if not isinstance(body, BodySpheres):
            raise TypeError(f"{name}: body must be a safetyfilter.BodySpheres, got {type(body).__name__}")
        m = nonnegative(margin, f"{name}: margin")
        if pairs is None:
            P = self.default_pairs(body, margin=m)
        else:
            P = _as_pairs(pairs, body.size, name, _parent_joints(body))
        if P.shape[0] == 0:
            raise ConfigurationError(f"{name}: pairs: there is no pair to keep apart")
        self.pairs = P
        labels = [f"{i}-{j}" for i, j in P.tolist()]
        super().__init__(body, P.shape[0], gamma, labels, name, margin, violation_tol)

    @staticmethod
    def default_pairs(body: BodySpheres, margin: float = 0.0) -> np.ndarray:
        """The pairs of spheres :class:`SelfClearance` keeps apart by default.

        Sphere ``i`` and ``j`` form a pair when their frames' parent joints differ and neither joint is the
        other's parent in the kinematic tree (links that are not adjacent: a joint's two links always touch),
        and their spheres (with ``margin``) do not overlap at ``body.robot.q_home`` (the robot's home pose is
        collision-free: an overlap there is the sphere model's, not the robot's).

        Parameters
        ----------
        body : safetyfilter.BodySpheres
            The spheres.
        margin : float
            The clearance the rows will keep (>= 0, m).

        Returns
        -------
        numpy.ndarray
            (P, 2) int64 pairs ``i < j``, in lexicographic order.
        """
        model = body.robot.model
        joint = [model.frames[int(f)].parentJoint for f in body.frame_ids]
        P = body.positions(body.robot.q_home)
        out = []
        for i, j in itertools.combinations(range(body.size), 2):
            a, b = joint[i], joint[j]
            if a == b or model.parents[a] == b or model.parents[b] == a:
                continue
            if np.linalg.norm(P[i] - P[j]) <= body.radii[i] + body.radii[j] + margin:
                continue
            out.append((i, j))
        return np.array(out, dtype=np.int64).reshape(-1, 2)

    def evaluate(self, kin, h, hdot, A, b) -> None:
        """Write the rows at this step's kinematics (see the class docstring).

        Parameters
        ----------
        kin : safetyfilter.systems.FrameKinematics
            A manipulator's kinematics of this step (reads ``model``, ``data``, ``qd``).
        h, hdot : numpy.ndarray
            Views (size,).
        A : numpy.ndarray
            View (size, nv).
        b : numpy.ndarray
            View (size,).
        """
        s = self._spheres(kin)
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        p, J, pdot, drift = s["p"], s["J"], s["pdot"], s["drift"]
        off = self.body.radii[i] + self.body.radii[j] + self.margin
        _distance_rows(p[i] - p[j], pdot[i] - pdot[j], J[i] - J[j], drift[i] - drift[j], -1.0, off, h, hdot, A, b)

    def _values(self, P: np.ndarray) -> np.ndarray:
        i, j = self.pairs[:, 0], self.pairs[:, 1]  # (evaluate's operations, over any leading axes of P)
        off = self.body.radii[i] + self.body.radii[j] + self.margin
        return (_distances(P[..., i, :] - P[..., j, :]) - off) * -1.0


def _as_pairs(pairs, n: int, name: str, links=None) -> np.ndarray:
    arr = np.asarray(pairs)
    if arr.size == 0:
        arr = np.zeros((0, 2), dtype=np.int64)
    integer = np.issubdtype(arr.dtype, np.integer) or (
        arr.dtype == object and all(isinstance(x, (int, np.integer)) and not isinstance(x, bool) for x in arr.ravel()))
    if arr.ndim != 2 or arr.shape[1] != 2 or not integer:
        raise ConfigurationError(f"{name}: pairs must be (P, 2) integer sphere indices, got {np.asarray(pairs)!r}")
    arr = arr.astype(np.int64)
    bad = np.flatnonzero((arr < 0).any(axis=1) | (arr >= n).any(axis=1))
    if bad.size:
        raise ConfigurationError(f"{name}: pairs {arr[bad].tolist()} index spheres out of range 0 .. {n - 1}")
    same = np.flatnonzero(arr[:, 0] == arr[:, 1])
    if same.size:
        raise ConfigurationError(f"{name}: pairs {arr[same].tolist()} pair a sphere with itself")
    if links is not None:  # (links: each sphere's parent joint: frames on one joint are one rigid body)
        one = [[int(i), int(j)] for i, j in arr.tolist() if links[i] == links[j]]
        if one:
            raise ConfigurationError(f"{name}: pairs {one} pair two spheres of one rigid body (frames on one joint "
                                     "move together and may overlap for good: such a row could never be met)")
    key = np.sort(arr, axis=1)
    _, counts = np.unique(key, axis=0, return_counts=True)
    if (counts > 1).any():
        raise ConfigurationError(f"{name}: pairs given more than once (in either order): "
                                 f"{np.unique(key, axis=0)[counts > 1].tolist()}")
    return arr


def _check_name(name) -> None:
    """A constraint's name labels its rows: a non-empty string."""
    if not isinstance(name, str) or not name:
        raise ConfigurationError(f"name must be a non-empty string (it labels the rows), got {name!r}")


def _model_difference(a, b) -> str:
    """What first differs between two Pinocchio models (for an error message)."""
    if (a.nq, a.nv) != (b.nq, b.nv):
        return f"nq, nv = {a.nq}, {a.nv} against {b.nq}, {b.nv}"
    for k in range(min(a.njoints, b.njoints)):
        if a.names[k] != b.names[k]:
            return f"joint {k} is {a.names[k]!r} against {b.names[k]!r}"
        if a.jointPlacements[k] != b.jointPlacements[k]:
            moved = "the base is placed elsewhere" if k == 1 else f"joint {a.names[k]!r} is placed elsewhere"
            return f"{moved}: {a.jointPlacements[k].translation.round(6).tolist()} against " \
                   f"{b.jointPlacements[k].translation.round(6).tolist()}"
    names_a, names_b = [f.name for f in a.frames], [f.name for f in b.frames]
    if names_a != names_b:
        diff = next((x, y) for x, y in zip([*names_a, None], [*names_b, None], strict=False) if x != y)
        return f"frame {diff[0]!r} against {diff[1]!r}"
    return "other inertias, limits or frame placements"


def _parent_joints(body) -> list[int]:
    """Each sphere's parent joint: spheres of frames on one joint are on one rigid body."""
    frames = body.robot.model.frames
    return [int(frames[int(f)].parentJoint) for f in body.frame_ids]
