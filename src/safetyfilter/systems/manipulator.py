"""A manipulator from a URDF (Pinocchio): joint state ``(q, v)``, input ``q_dd``, one controlled frame."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import pinocchio as pin

from .._validation import as_vector, positive, state_array_problem, strict_keywords
from ..errors import ConfigurationError, StateError
from ..rotations import from_xyzw
from .base import FrameKinematics
from .cartesian import CartesianState
from .joint_state import JointState

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
# Pinocchio's joint models by the unit of their velocity (rad/s or m/s); any other joint's inputs are "other"
_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned", "JointModelRUBX",
             "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned")
_PRISMATIC = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")
_UNBOUNDED = 1e30  # Pinocchio marks a missing limit with the largest double: read anything beyond as inf


@strict_keywords
class Manipulator:
    """A robot arm with input ``u = q_dd`` (``input_dim = nv``) and one controlled frame, from a Pinocchio model.

    **Kinematics** (:meth:`kinematics`, once per step, shared by every row): the frame's position ``p`` and
    rotation ``R`` in the world, its twist ``[v; w] = J(q) qd`` and the frame Jacobian ``J`` (6 x nv), both
    LOCAL_WORLD_ALIGNED (the frame's origin, world axes; rows ``[linear; angular]``, as the constraints
    expect), and ``drift = Jdot qd``, the frame's acceleration at zero joint acceleration. The drift is the
    *classical* acceleration ``[p_dd; w_dot]`` (what ``d/dt [v; w]`` is), not Pinocchio's spatial
    acceleration, whose linear part differs by ``w x v``. Pinocchio's ``getFrameJacobianTimeVariation`` in
    LOCAL_WORLD_ALIGNED is the time derivative of that Jacobian, so ``J u + drift`` is the classical frame
    acceleration under ``q_dd = u`` (the finite-difference tests check this). Calls per step:
    ``computeJointJacobiansTimeVariation`` (joint placements, ``J`` and ``dJ`` of every joint in one pass),
    ``updateFramePlacement``, ``getFrameJacobian``, ``getFrameJacobianTimeVariation``, then two products.
    ``position`` and ``rotation`` are views into the Pinocchio data, refreshed in place every step.

    **Step** (:meth:`step`): explicit Euler at ``dt``, ``q+ = integrate(q, T v)`` (Pinocchio's exponential map
    on the configuration space, plain addition for revolute and prismatic joints), ``v+ = v + T u``.

    **Limits** from the URDF: ``position_lower``/``position_upper`` (nq,), ``velocity_limit`` and
    ``torque_limit`` (nv,) (``model.effortLimit``); missing ones are ``inf``. URDF has no acceleration limits:
    ``acceleration_limit`` (nv,) is given by the caller (or :meth:`panda`) and is otherwise ``None``;
    ``u_min``/``u_max`` are ``-/+ acceleration_limit``, the input bounds of a QP backend.

    Build with :meth:`from_urdf`, :meth:`panda` or directly from a ``pinocchio.Model``. ``frame`` is the name
    of a Pinocchio frame (a link, a joint or a fixed frame of the URDF). ``q_home`` is a reference
    configuration (default: the neutral one), used by :meth:`state` when no ``q`` is given.

    **The model is read at construction** by the filters built on the robot (the compiled core copies it):
    do not edit ``model`` in place afterwards; build a new robot.

    **Copies**: ``copy.deepcopy`` and ``pickle`` keep the model (``pinocchio.Model`` pickles exactly, so a pickle
    is self-contained: no URDF is read again) and every attribute, and build the Pinocchio data and the
    kinematics views anew. :meth:`bind` gives a private kinematics workspace (what a filter takes).

    Parameters
    ----------
    model : pinocchio.Model
        The robot's model.
    frame : str
        The controlled frame's name in the model.
    dt : float, optional
        The integrator step (> 0); :meth:`step` needs it, here or per call.
    acceleration_limit : float or array_like, optional
        Joint acceleration limits (nv,) (> 0, inf: none), used by :meth:`brake` and the joint-limit defaults.
    q_home : array_like, optional
        The home configuration (nq,); default the model's neutral one.
    name : str, optional
        A name for reports; default the model's.

    Raises
    ------
    TypeError
        ``model`` not a ``pinocchio.Model``.
    ValueError
        An unknown ``frame``, ``dt`` not > 0, an acceleration limit <= 0, or arrays of the wrong shape.
    """

    identity_jacobian = False

    def __init__(self, model: pin.Model, frame: str, dt: float | None = None, *, acceleration_limit=None,
                 q_home=None, name: str | None = None):
        if not isinstance(model, pin.Model):
            raise TypeError(f"model must be a pinocchio.Model, got {type(model).__name__}")
        if not isinstance(frame, str) or not model.existFrame(frame):
            names = [f.name for f in model.frames if f.type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME)]
            shown = ", ".join(names[-12:])
            more = f" ({len(names)} body/fixed frames in all)" if len(names) > 12 else ""
            raise ConfigurationError(f"frame {frame!r} is not a frame of the model {model.name!r}; some valid names: "
                                     f"{shown}{more}")
        self.model = model
        self.name = name or model.name
        self.frame, self.frame_id = frame, model.getFrameId(frame)
        self.nq, self.nv = model.nq, model.nv
        # nq == nv: only revolute / prismatic (vector-space) joints, where integrate(q, dq) = q + dq and
        # difference(q0, q1) = q1 - q0 (one numpy call instead of a Pinocchio one, with the same arithmetic)
        self.euclidean = model.nq == model.nv
        self.input_dim = model.nv
        self.dt = None if dt is None else positive(dt, "dt")
        self.position_lower = _limits(model.lowerPositionLimit, -1.0)
        self.position_upper = _limits(model.upperPositionLimit, 1.0)
        self.velocity_limit = _limits(model.velocityLimit, 1.0)
        self.torque_limit = _limits(model.effortLimit, 1.0)
        if acceleration_limit is None:
            self.acceleration_limit = None
        else:
            acc = as_vector(acceleration_limit, "acceleration_limit", self.nv, allow_inf=True)
            if (acc <= 0).any():
                raise ConfigurationError(f"acceleration_limit must be > 0 on every joint, got {acc.tolist()}")
            self.acceleration_limit = acc
        self.q_home = pin.neutral(model) if q_home is None else self._q(q_home, "q_home")
        self._workspaces()

    def _workspaces(self) -> None:
        """The per-step buffers (never copied or pickled: each copy builds its own, see ``__getstate__``)."""
        self._aux = self.model.createData()  # for helpers off the control loop: they never touch the step's views
        self._own = self.bind()
        self.data = self._own.data

    def __getstate__(self) -> dict:
        # Pinocchio data and the kinematics views into it are per-object workspaces: a pickle or a deep copy
        # would turn the views into independent arrays that the data no longer writes (a frozen pose). The
        # copy keeps the model (pinocchio.Model pickles exactly) and rebuilds its workspaces.
        state = self.__dict__.copy()
        for key in ("_aux", "_own", "data"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._workspaces()

    def bind(self) -> ManipulatorKinematics:
        """A private kinematics workspace (its own Pinocchio ``Data`` and output arrays).

        A :class:`~safetyfilter.SafetyFilter` takes one at construction, so that filters (and threads) sharing
        this robot never write into each other's kinematics; :meth:`kinematics` uses the robot's own one.

        Returns
        -------
        ManipulatorKinematics
            Its ``kinematics(state)`` is :meth:`kinematics` on buffers nobody else writes.
        """
        return ManipulatorKinematics(self)

    # --- construction -------------------------------------------------------------------------------------

    @classmethod
    @strict_keywords
    def from_urdf(cls, path, frame: str, dt: float | None = None, *, locked_joints=None, acceleration_limit=None,
                  q_home=None, base_position=None, base_rotation=None) -> Manipulator:
        """Build from a URDF file (kinematics and inertias only: meshes are not read).

        ``locked_joints``: joint names to freeze (e.g. a gripper's fingers), a list (frozen at the neutral
        configuration) or a ``{name: position}`` mapping. ``base_position`` (3,) and ``base_rotation`` (3 x 3)
        place the robot's root in the world (default: the URDF's world frame).

        Parameters
        ----------
        path : str or pathlib.Path
            The URDF file.
        frame : str
            The controlled frame.
        dt, acceleration_limit, q_home
            As for :class:`~safetyfilter.Manipulator`.
        locked_joints : sequence of str or dict, optional
            Joints to freeze (see above).
        base_position, base_rotation : array_like, optional
            The root's placement in the world.

        Returns
        -------
        safetyfilter.Manipulator

        Raises
        ------
        FileNotFoundError
            No file at ``path``.
        ValueError
            A URDF that cannot be read, unknown joints to lock, or the errors of :class:`~safetyfilter.Manipulator`.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"URDF not found: {path}")
        try:
            model = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError) as exc:
            raise ConfigurationError(f"could not read the URDF {path}: {exc}") from exc
        if locked_joints:
            model = _lock_joints(model, locked_joints)
        if base_position is not None or base_rotation is not None:
            _place_base(model, base_position, base_rotation)
        return cls(model, frame, dt, acceleration_limit=acceleration_limit, q_home=q_home)

    @classmethod
    @strict_keywords
    def panda(cls, dt: float | None = None, frame: str = "panda_hand_tcp", *, base_position=None,
              base_rotation=None) -> Manipulator:
        """The Franka Emika Panda of ``example-robot-data`` (``pip install 'safetyfilter[robots]'``).

        7 DoF: the two finger joints are locked (closed). Default frame ``panda_hand_tcp``, the URDF's tool
        centre point 0.1034 m along the hand's z axis, between the fingertips: where a person grasps the
        tool and where the wrench is applied. ``q_home`` is Franka's "ready" pose
        ``[0, -pi/4, 0, -3 pi/4, 0, pi/2, pi/4]`` (TCP at about (0.307, 0, 0.487) m, pointing down).
        See :mod:`safetyfilter.systems.panda` for the limits, including the acceleration limits (Franka's
        datasheet; URDF has none).

        Parameters
        ----------
        dt : float, optional
            The integrator step (> 0).
        frame : str
            The controlled frame.
        base_position, base_rotation : array_like, optional
            The robot's base in the world.

        Returns
        -------
        safetyfilter.Manipulator

        Raises
        ------
        ImportError
            ``example-robot-data`` (the ``robots`` extra) is not installed.
        """
        from . import panda as _panda

        return cls.from_urdf(_panda.urdf_path(), frame, dt, locked_joints=_panda.LOCKED_JOINTS,
                             acceleration_limit=_panda.ACCELERATION_LIMIT, q_home=_panda.Q_HOME,
                             base_position=base_position, base_rotation=base_rotation)

    # --- the System protocol ------------------------------------------------------------------------------

    def validate_state(self, state) -> None:
        """Refuse anything but a finite :class:`~safetyfilter.JointState` of this robot's sizes.

        Parameters
        ----------
        state : safetyfilter.JointState

        Raises
        ------
        TypeError
            ``state`` is not a :class:`~safetyfilter.JointState`.
        ValueError
            ``q`` not (nq,) or ``v`` not (nv,), or NaN or inf in them.
        """
        if type(state) is not JointState and not isinstance(state, JointState):
            raise TypeError(f"state must be a JointState, got {type(state).__name__}")
        q, v = state.q, state.v
        if not isinstance(q, np.ndarray) or not isinstance(v, np.ndarray):
            raise StateError(f"state.q and state.v must be float arrays of shapes ({self.nq},) and ({self.nv},), got "
                             f"{type(q).__name__} and {type(v).__name__}: replaced in place; assign into them "
                             "(state.q[:] = ...) or build a new JointState")
        for name, arr, size in (("q", q, self.nq), ("v", v, self.nv)):
            problem = state_array_problem(arr, size)
            if problem is not None and arr.shape == (size,):  # (another shape: the message below)
                raise StateError(f"state.{name} must be {size} real numbers, got {problem}: replaced in place; "
                                 f"assign into it (state.{name}[:] = ...) or build a new JointState")
        if q.shape != (self.nq,) or v.shape != (self.nv,):
            raise StateError(f"state must have q of shape ({self.nq},) and v of shape ({self.nv},) for "
                             f"{self.name!r}, got {q.shape} and {v.shape}")
        # JointState validates at construction, but its arrays can be changed in place: one float sum is
        # NaN or inf if any entry is (or if the entries overflow, which no joint state does)
        if not math.isfinite(sum(q.tolist()) + sum(v.tolist())):
            raise StateError(f"state must be finite (no NaN or inf), got q={q.tolist()}, v={v.tolist()}")

    def kinematics(self, state: JointState) -> FrameKinematics:
        """Frame pose, twist, ``J`` and ``drift = Jdot v`` at ``state`` (see the class docstring).

        The returned object and its arrays are reused by the next call (on this robot's own workspace: a
        filter computes its kinematics on a private one, see :meth:`bind`).

        Parameters
        ----------
        state : safetyfilter.JointState

        Returns
        -------
        safetyfilter.systems.FrameKinematics
        """
        return self._own.kinematics(state)

    def brake(self, state: JointState, out: np.ndarray) -> np.ndarray:
        """The fallback of last resort: ``q_dd = -v / T`` (rest in one step), clipped to the acceleration limits.

        Parameters
        ----------
        state : safetyfilter.JointState
        out : numpy.ndarray
            Where to write the input (nv,).

        Returns
        -------
        numpy.ndarray
            ``out``.
        """
        np.multiply(state.v, -1.0 / self._step_size(None), out=out)
        if self.acceleration_limit is not None:
            np.clip(out, -self.acceleration_limit, self.acceleration_limit, out=out)
        return out

    # --- stepping and helpers -----------------------------------------------------------------------------

    def step(self, state: JointState, u, dt: float | None = None, out: JointState | None = None) -> JointState:
        """One explicit Euler step of length ``dt`` (default: the robot's) under ``q_dd = u``.

        Returns a new state, or writes into ``out`` (which may be ``state`` itself: an in-place step).

        Parameters
        ----------
        state : safetyfilter.JointState
            The state at the start of the step.
        u : array_like
            The joint accelerations (nv,).
        dt : float, optional
            The step (> 0); default the robot's.
        out : safetyfilter.JointState, optional
            Where to write the new state (may be ``state``).

        Returns
        -------
        safetyfilter.JointState

        Raises
        ------
        TypeError, ValueError
            ``state`` as :meth:`validate_state` refuses it; ``u`` not of shape (nv,), or no ``dt`` here nor in
            the robot.
        """
        self.validate_state(state)  # (a state whose arrays were replaced in place: refused, naming them)
        T = self._step_size(dt)
        u = np.asarray(u, dtype=float)
        if u.shape != (self.nv,):
            raise StateError(f"u must have shape ({self.nv},), got {u.shape}")
        return self._advance(state, u, T, out)

    def _advance(self, state: JointState, u: np.ndarray, T: float, out: JointState | None = None) -> JointState:
        """:meth:`step` after its checks: ``state`` valid, ``u`` a float array (nv,), ``T`` the step (the
        simulation's loop calls it on the state the filter has just validated)."""
        if out is None:
            out = state.copy()
        self._integrate(state.q, T * state.v, out.q)
        np.add(state.v, T * u, out=out.v)
        return out

    def _integrate(self, q: np.ndarray, dq: np.ndarray, out: np.ndarray) -> None:
        """``out = integrate(q, dq)``: the configuration update of :meth:`step` (plain addition on revolute and
        prismatic joints, Pinocchio's exponential map otherwise); the one place, which the predictor shares."""
        if self.euclidean:
            np.add(q, dq, out=out)
        else:
            out[:] = pin.integrate(self.model, q, dq)

    def predictor(self) -> ManipulatorPredictor:
        """A private workspace that predicts the controlled frame's next poses through :meth:`step`'s own
        configuration update (what :class:`~safetyfilter.DiscreteInvarianceLaw` asks the filter for).

        Returns
        -------
        safetyfilter.systems.ManipulatorPredictor

        Raises
        ------
        safetyfilter.ConfigurationError
            The robot has no ``dt``.
        """
        return ManipulatorPredictor(self)

    def state(self, q=None, v=None) -> JointState:
        """A validated :class:`JointState` for this robot (defaults: ``q_home`` and rest).

        Parameters
        ----------
        q : array_like, optional
            The configuration (nq,); default ``q_home``.
        v : array_like, optional
            The velocity (nv,); default zeros.

        Returns
        -------
        safetyfilter.JointState

        Raises
        ------
        ValueError
            Sizes that do not match the robot, NaN or inf.
        """
        q = self.q_home if q is None else self._q(q, "q", StateError)
        v = np.zeros(self.nv) if v is None else as_vector(v, "v", self.nv, error=StateError)
        return JointState(q, v)

    def frame_pose(self, q) -> tuple[np.ndarray, np.ndarray]:
        """The controlled frame's ``(position, rotation)`` at ``q`` (copies; not for the control loop).

        Parameters
        ----------
        q : array_like
            The configuration (nq,).

        Returns
        -------
        tuple of numpy.ndarray
            The position (3,) and the rotation matrix (3, 3).
        """
        q = self._q(q, "q")
        pin.framesForwardKinematics(self.model, self._aux, q)
        M = self._aux.oMf[self.frame_id]
        return M.translation.copy(), M.rotation.copy()

    def frame_state(self, state: JointState, out: CartesianState | None = None, *,
                    kinematics: FrameKinematics | None = None) -> CartesianState:
        """The controlled frame as a :class:`CartesianState` (pose, world twist), e.g. for an admittance law.

        The quaternion is ``(w, x, y, z)``, converted from Pinocchio's ``(x, y, z, w)`` here (the only place).
        Written into ``out`` when given, and then kept on the hemisphere of ``out``'s previous quaternion, so
        that a sequence of calls gives a continuous quaternion (``q`` and ``-q`` are the same rotation).
        ``kinematics``: the result of :meth:`kinematics` at this very ``state``, to read the pose and twist
        from it instead of a second forward-kinematics pass (a control loop that has them already).

        Parameters
        ----------
        state : safetyfilter.JointState
        out : safetyfilter.CartesianState, optional
            Where to write the frame state.
        kinematics : safetyfilter.systems.FrameKinematics, optional
            :meth:`kinematics` at ``state``, to reuse.

        Returns
        -------
        safetyfilter.CartesianState
        """
        self.validate_state(state)
        if kinematics is not None and out is not None:
            return _frame_state_from(kinematics, out)
        model, data, fid = self.model, self._aux, self.frame_id
        pin.forwardKinematics(model, data, state.q, state.v)
        M = pin.updateFramePlacement(model, data, fid)
        quat = from_xyzw(pin.Quaternion(M.rotation).coeffs())
        twist = pin.getFrameVelocity(model, data, fid, _LWA).vector
        if out is None:
            return CartesianState(M.translation, quat / math.sqrt(float(quat @ quat)), twist[:3], twist[3:])
        if float(quat @ out.quaternion) < 0.0:
            quat = -quat
        out.position[:] = M.translation
        out.quaternion[:] = quat / math.sqrt(float(quat @ quat))
        out.twist[:] = twist
        return out

    def frame_jacobian(self, q) -> np.ndarray:
        """``J(q)`` (6 x nv, LOCAL_WORLD_ALIGNED, rows [linear; angular]); a copy, off the control loop.

        Parameters
        ----------
        q : array_like
            The configuration (nq,).

        Returns
        -------
        numpy.ndarray
            ``J`` (6, nv).
        """
        return pin.computeFrameJacobian(self.model, self._aux, self._q(q, "q"), self.frame_id, _LWA).copy()

    @property
    def u_min(self) -> np.ndarray | None:
        """Lower input bound ``-acceleration_limit`` (``None`` without acceleration limits)."""
        return None if self.acceleration_limit is None else -self.acceleration_limit

    @property
    def u_max(self) -> np.ndarray | None:
        """Upper input bound ``acceleration_limit`` (``None`` without acceleration limits)."""
        return self.acceleration_limit

    @property
    def input_groups(self) -> tuple[str, ...]:
        """The group of each input ``q_dd[i]`` (:data:`~safetyfilter.systems.base.INPUT_GROUPS`), in velocity
        order: ``joint`` (rad/s^2) for a revolute joint, ``prismatic`` (m/s^2) for a prismatic one, ``other`` for
        each component of any other joint (a free flyer, a spherical joint). The Panda's: seven ``joint``."""
        out = ["other"] * self.nv
        for j, jm in enumerate(self.model.joints):
            if j == 0 or jm.nv == 0:
                continue
            kind = jm.shortname()
            group = "joint" if kind in _REVOLUTE else "prismatic" if kind in _PRISMATIC else "other"
            out[jm.idx_v:jm.idx_v + jm.nv] = [group] * jm.nv
        return tuple(out)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The names of the model's joints in model order, without Pinocchio's root ``"universe"``."""
        return tuple(self.model.names[j] for j in range(1, self.model.njoints))

    def joint_dofs(self) -> list[tuple[str, int, int, int, int]]:
        """``(name, idx_q, idx_v, nq, nv)`` of every joint, in model order.

        Returns
        -------
        list of tuple
            ``(name, idx_q, idx_v, nq, nv)`` per joint.
        """
        return [(self.model.names[j], jm.idx_q, jm.idx_v, jm.nq, jm.nv)
                for j, jm in enumerate(self.model.joints) if j > 0]

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
        """A uniformly random ``q`` inside the position limits shrunk by ``margin`` (bounded 1-DoF joints).

        Parameters
        ----------
        rng : numpy.random.Generator
        margin : float
            Distance (>= 0, rad or m) kept from every position limit.

        Returns
        -------
        numpy.ndarray
            ``q`` (nq,).
        """
        q = self.q_home.copy()
        for _, iq, _, nq, nv in self.joint_dofs():
            lo, up = self.position_lower[iq], self.position_upper[iq]
            if nq == nv == 1 and np.isfinite(lo) and np.isfinite(up):
                q[iq] = rng.uniform(lo + margin, up - margin)
        return q

    def __repr__(self) -> str:
        return f"Manipulator({self.name!r}, frame={self.frame!r}, nq={self.nq}, nv={self.nv}, dt={self.dt})"

    def _q(self, q, name: str, error: type[ValueError] = ConfigurationError) -> np.ndarray:
        return as_vector(q, name, self.nq, error=error)

    def _step_size(self, dt: float | None) -> float:
        T = self.dt if dt is None else positive(dt, "dt")
        if T is None:
            raise ConfigurationError("dt must be given (here or to Manipulator(dt=...)) and be > 0")
        return T


class ManipulatorKinematics:
    """One kinematics workspace of a :class:`~safetyfilter.Manipulator` (from :meth:`~safetyfilter.Manipulator.bind`).

    Holds its own Pinocchio ``Data`` and :class:`~safetyfilter.systems.FrameKinematics`; ``position`` and
    ``rotation`` of the
    latter are views into that data, refreshed in place by every :meth:`kinematics`. Not picklable on
    purpose (views do not survive a pickle): pickle the robot, and bind again.

    Parameters
    ----------
    robot : safetyfilter.Manipulator
        The robot whose model and controlled frame the workspace computes (it shares the robot's Pinocchio
        ``Model``, and has its own ``Data``).
    """

    __slots__ = ("_drift", "_kin", "_live_views", "_twist", "data", "frame_id", "model")

    def __init__(self, robot: Manipulator):
        self.model, self.frame_id = robot.model, robot.frame_id
        self.data = robot.model.createData()
        self._twist, self._drift = np.zeros(6), np.zeros(6)
        placement = self.data.oMf[self.frame_id]
        # views into the Pinocchio data: updateFramePlacement rewrites them in place
        # model and data: rows on other frames than the controlled one (body spheres) read this step's Pinocchio
        # data (computeJointJacobiansTimeVariation ran on it), each filter on its own workspace
        self._kin = FrameKinematics(position=placement.translation, rotation=placement.rotation,
                                    twist=self._twist, drift=self._drift, model=self.model, data=self.data)
        self._live_views = True
        self._live_views = self._views_follow(robot.q_home, robot.nv)

    def __reduce__(self):
        raise TypeError("a ManipulatorKinematics workspace holds views into its Pinocchio data and cannot be "
                        "copied or pickled: copy the Manipulator and call bind() on the copy")

    def kinematics(self, state: JointState) -> FrameKinematics:
        """:meth:`~safetyfilter.Manipulator.kinematics` on this workspace (the result is reused by the next call).

        Parameters
        ----------
        state : safetyfilter.JointState
            The joint state of this step: ``q`` (nq,) and ``v`` (nv,).

        Returns
        -------
        safetyfilter.systems.FrameKinematics
            This workspace's kinematics (the same object every call): the frame's ``position`` (3,) and
            ``rotation`` (3, 3), its world-frame ``twist = J v`` (6,), ``jacobian`` ``J`` (6, nv) and
            ``drift = Jdot v`` (6,), with ``q`` and ``qd`` the state's arrays.
        """
        model, data, fid = self.model, self.data, self.frame_id
        q, v = state.q, state.v
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        pin.updateFramePlacement(model, data, fid)
        J = pin.getFrameJacobian(model, data, fid, _LWA)
        J.dot(v, out=self._twist)
        pin.getFrameJacobianTimeVariation(model, data, fid, _LWA).dot(v, out=self._drift)
        kin = self._kin
        kin.jacobian, kin.q, kin.qd = J, q, v
        if not self._live_views:
            M = data.oMf[fid]
            kin.set_pose(M.translation, rotation=M.rotation)
        return kin

    def _views_follow(self, q: np.ndarray, nv: int) -> bool:
        """Whether the pose views taken at construction see the data Pinocchio writes (bindings that return
        copies of ``data.oMf[i]`` would leave them stale: then the pose is read anew every step)."""
        kin = self.kinematics(JointState(q, np.zeros(nv)))
        M = self.data.oMf[self.frame_id]
        live = bool(np.array_equal(kin.position, M.translation) and np.array_equal(kin.rotation, M.rotation))
        if not live:
            kin.set_pose(M.translation, rotation=M.rotation)
        return live


class ManipulatorPredictor:
    """The controlled frame's poses one and two steps ahead, through the robot's own configuration update.

    Made by :meth:`~safetyfilter.Manipulator.predictor` (its own Pinocchio ``Data``). :meth:`next_pose`: the
    frame at ``q+ = integrate(q, T v)`` (independent of this step's input); :meth:`pose_after`: at
    ``q++ = integrate(q+, T (v + T u))``, with ``jacobian = J(q++)``: on revolute and prismatic joints
    ``d q++ / d u = T^2 I`` exactly, so a row's ``G`` there times it is its ``d h / d u`` over ``T^2`` (for
    other joints, to first order). The twist of both kinematics is zero: only poses are predicted.

    Parameters
    ----------
    robot : safetyfilter.Manipulator
        The robot (with a ``dt``).
    """

    __slots__ = ("_q1", "_q2", "_robot", "_v1", "_zero_twist", "data", "dt", "frame_id", "kin1", "kin2", "model")

    def __init__(self, robot: Manipulator):
        self._robot, self.model, self.frame_id = robot, robot.model, robot.frame_id
        self.dt = robot._step_size(None)
        self.data = robot.model.createData()
        self._q1, self._q2, self._v1 = np.zeros(robot.nq), np.zeros(robot.nq), np.zeros(robot.nv)
        self._zero_twist = np.zeros(6)
        # joint-space rows predicted on the body (ArmClearance) read the predicted configuration's data: after
        # next_pose its placements (framesForwardKinematics), after pose_after also its joint Jacobians; moving
        # geometry is evaluated at the predicted times (ahead)
        self.kin1 = FrameKinematics(twist=self._zero_twist, model=self.model, data=self.data, ahead=self.dt)
        self.kin2 = FrameKinematics(twist=self._zero_twist, model=self.model, data=self.data, ahead=2.0 * self.dt)

    def __reduce__(self):
        raise TypeError("a ManipulatorPredictor holds Pinocchio data and cannot be copied or pickled: copy the "
                        "Manipulator and call predictor() on the copy")

    def next_pose(self, state: JointState) -> FrameKinematics:
        """The frame after this step, at ``integrate(q, T v)``.

        Parameters
        ----------
        state : safetyfilter.JointState

        Returns
        -------
        safetyfilter.systems.FrameKinematics
            This workspace's (valid until the next call).
        """
        self._robot._integrate(state.q, self.dt * state.v, self._q1)
        self._v1[:] = state.v
        pin.framesForwardKinematics(self.model, self.data, self._q1)
        M = self.data.oMf[self.frame_id]
        kin = self.kin1
        kin.set_pose(M.translation.copy(), rotation=M.rotation.copy())
        kin.q, kin.qd = self._q1, state.v
        return kin

    def pose_after(self, u: np.ndarray) -> FrameKinematics:
        """The frame after the next step when this step's input is ``u`` (after :meth:`next_pose`), with
        ``jacobian = J(q++)``.

        Parameters
        ----------
        u : numpy.ndarray
            This step's joint accelerations (nv,).

        Returns
        -------
        safetyfilter.systems.FrameKinematics
            This workspace's (valid until the next call).
        """
        T = self.dt
        v2 = self._v1 + T * u
        self._robot._integrate(self._q1, T * v2, self._q2)
        model, data, fid = self.model, self.data, self.frame_id
        pin.computeJointJacobians(model, data, self._q2)
        M = pin.updateFramePlacement(model, data, fid)
        kin = self.kin2
        kin.set_pose(M.translation.copy(), rotation=M.rotation.copy())
        kin.jacobian = pin.getFrameJacobian(model, data, fid, _LWA)
        kin.q, kin.qd = self._q2, v2
        return kin


def _frame_state_from(kin: FrameKinematics, out: CartesianState) -> CartesianState:
    """Pose and twist of ``kin`` into ``out``; the quaternion by Shepperd's method on floats (a handful of
    scalar operations beat the numpy calls on a 3 x 3 matrix), on the hemisphere of ``out``'s previous one."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = kin.rotation.tolist()
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    pw, px, py, pz = out.quaternion.tolist()
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    if w * pw + x * px + y * py + z * pz < 0.0:
        n = -n
    out.quaternion[...] = (w * n, x * n, y * n, z * n)
    out.position[...] = kin.position
    out.twist[...] = kin.twist
    return out


def _limits(values, sign: float) -> np.ndarray:
    out = np.array(values, dtype=float)
    out[np.abs(out) >= _UNBOUNDED] = sign * np.inf
    return out


def _lock_joints(model: pin.Model, locked: Iterable[str] | Mapping[str, float]) -> pin.Model:
    q_ref = pin.neutral(model)
    names = list(locked)
    ids = []
    for jname in names:
        if not model.existJointName(jname):
            valid = ", ".join(model.names[j] for j in range(1, model.njoints))
            raise ConfigurationError(f"locked_joints: {jname!r} is not a joint of the model; joints: {valid}")
        jid = model.getJointId(jname)
        ids.append(jid)
        if isinstance(locked, Mapping):
            jm = model.joints[jid]
            q_ref[jm.idx_q:jm.idx_q + jm.nq] = as_vector(np.ravel(locked[jname]), f"locked_joints[{jname!r}]", jm.nq)
    return pin.buildReducedModel(model, ids, q_ref)


def _place_base(model: pin.Model, position, rotation) -> None:
    p = np.zeros(3) if position is None else as_vector(position, "base_position", 3)
    R = np.eye(3) if rotation is None else np.array(rotation, dtype=float)
    if R.shape != (3, 3) or not np.isfinite(R).all() or not np.allclose(R.T @ R, np.eye(3), atol=1e-9) \
            or np.linalg.det(R) < 0:
        raise ConfigurationError(f"base_rotation must be a 3 x 3 rotation matrix, got {R.tolist()}")
    base = pin.SE3(R, p)
    for j in range(1, model.njoints):
        if model.parents[j] == 0:
            model.jointPlacements[j] = base * model.jointPlacements[j]
    for f in model.frames:
        if f.parentJoint == 0 and f.name != "universe":
            f.placement = base * f.placement
