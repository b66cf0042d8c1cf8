"""Perturbations of a run: a delayed command, a noisy measured state, a wrong plant model.

Every registered scenario takes them as options (``safetyfilter.scenarios.get(name, delay=2)``, the CLI's
``--delay``, ``--noise``, ``--model-error`` on ``run`` and ``bench``); :func:`perturb` applies them to a
:class:`~safetyfilter.harness.scenarios.Scenario` object. With all three zero the scenario is returned unchanged and the
run is bit-identical to the plain one.

Where each acts, in the structure of :func:`~safetyfilter.harness.simulate` (the filter's command ``u`` drives the
*desired* state by explicit Euler, and the tracking robot follows the desired state):

- ``delay`` (control steps, an integer >= 0): the command that reaches the integrator and the robot at step
  ``k`` is the filter's (clipped) command of step ``k - delay``; before the first one arrives it is zero. So
  ``x_{k+1} = x_k + T_A f(x_k, u_{k-delay})`` while the filter and the nominal act on ``x_k``: the filter's
  one-step prediction assumes ``u_k`` is applied now and it is not. ``Trajectory.u`` is the filter's command,
  ``Trajectory.u_applied`` the delayed one, and ``Trajectory.z`` the pseudo input ``A_k u_applied + b_k`` it
  realizes (so ``unmet`` counts the steps the delayed command misses the bound of its own step).
- ``noise`` (``sigma``, metres): the filter and the nominal controller see the desired state plus Gaussian noise,
  drawn once per run from ``numpy.random.default_rng(noise_seed)`` (default seed: the scenario's ``seed``, or
  0), independent per step and component, zero mean, with the standard deviation per field of
  :data:`NOISE_SCALE` times ``sigma``: ``sigma`` m on positions, ``10 sigma`` m/s and rad/s on the twist, and
  an orientation error of ``sigma`` rad per axis (the measured quaternion is ``exp(r / 2) * q`` with the
  world-frame rotation vector ``r ~ N(0, sigma^2 I)``); on a manipulator ``sigma`` rad on joint positions and
  ``10 sigma`` rad/s on joint velocities. The integrator and the robot keep the true state; ``Trajectory.h``
  holds the rows on the true desired state (what the metrics measure) and ``Trajectory.h_seen`` the rows the
  filter evaluated on the state it measured. ``hdot``, ``phi``, ``zhat`` and the other rows stay the filter's.
- ``model_error`` (a fraction > -1): the tracking robot's physical masses, inertias and viscous damping are
  ``(1 + model_error)`` times their nominal values while its controller keeps the nominal ones. For the PD
  and stiff Cartesian robots: ``mass``, ``inertia``, ``viscous`` and ``rotational_viscous``; for the Panda
  (:class:`~safetyfilter.harness.ComputedTorquePlant`): every link's mass and rotational inertia (lever unchanged)
  and the joint damping in a copy of the Pinocchio model that only the forward dynamics use (the computed
  torque keeps the nominal model). The filter's state is the desired one, so the model error reaches only
  the robot's actual pose (``overshoot_actual``), never the filter. A scenario that gives a
  ``physical_plant`` (the whole-arm ones, whose default is ``perfect``) runs the model error on it instead of
  its ``plant``; otherwise a plant without a physical model (``perfect``) is refused.
"""

from __future__ import annotations

import math
import numbers
import sys
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigurationError
from .plants.base import state_fields

PERTURBATION_OPTIONS = ("delay", "noise", "model_error", "noise_seed")
"""The scenario options every registered scenario takes (handled by the registry, not the factories)."""

VELOCITY_SCALE = 10.0
"""Standard deviation of the velocity noise per unit ``sigma`` (1/s): a velocity estimated from positions
filtered over about 0.1 s."""

ORIENTATION_SCALE = 1.0
"""Standard deviation of the orientation noise per axis per unit ``sigma`` (rad/m): a 1 mm position noise
comes with a 1 mrad orientation noise."""

NOISE_SCALE = {"position": 1.0, "quaternion": ORIENTATION_SCALE, "twist": VELOCITY_SCALE,
               "q": 1.0, "v": VELOCITY_SCALE}
"""Per state field, the noise's standard deviation per unit ``sigma`` (Cartesian: ``position``, ``quaternion``,
``twist``; manipulator: ``q``, ``v``)."""


@dataclass(frozen=True)
class Perturbation:
    """The perturbations of one run (see the module docstring for where each acts).

    Parameters
    ----------
    delay
        Control steps between the filter's command and the integrator and robot (integer >= 0).
    noise
        ``sigma`` of the measurement noise (m; per field :data:`NOISE_SCALE`), >= 0.
    model_error
        Fraction by which the robot's masses, inertias and damping are off (> -1).
    noise_seed
        Seed of the noise (integer >= 0).

    Attributes
    ----------
    delay : int
        As the parameter.
    noise : float
        As the parameter.
    model_error : float
        As the parameter.
    noise_seed : int
        As the parameter.

    Raises
    ------
    ConfigurationError
        For a value out of its range or of the wrong type (a bool, a non-integer delay or seed, a non-finite
        number), naming the parameter.
    """

    delay: int = 0
    noise: float = 0.0
    model_error: float = 0.0
    noise_seed: int = 0

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "delay", _integer(self.delay, "delay"))
        set_(self, "noise_seed", _integer(self.noise_seed, "noise_seed"))
        set_(self, "noise", _number(self.noise, "noise"))
        if self.noise < 0:
            raise ConfigurationError(f"noise must be >= 0 (the noise's sigma in metres), got {self.noise!r}")
        set_(self, "model_error", _number(self.model_error, "model_error"))
        if self.model_error <= -1:
            raise ConfigurationError(f"model_error must be > -1 (a fraction: masses times 1 + model_error), "
                                     f"got {self.model_error!r}")

    @property
    def none(self) -> bool:
        """Whether nothing is perturbed (delay, noise and model error all zero)."""
        return self.delay == 0 and self.noise == 0 and self.model_error == 0

    def label(self) -> str:
        """A short name: ``none``, or e.g. ``delay=2``, ``noise=0.001 model_error=0.2``.

        Returns
        -------
        str
            The non-zero perturbations as ``name=value``, space-separated, or ``"none"``.
        """
        parts = [f"{k}={getattr(self, k):g}" for k in ("delay", "noise", "model_error") if getattr(self, k)]
        return " ".join(parts) or "none"

    def describe(self) -> dict:
        """For report headers.

        Returns
        -------
        dict
            ``delay_steps``, ``noise_sigma``, ``model_error``, and ``noise_seed`` if there is noise.
        """
        out = {"delay_steps": self.delay, "noise_sigma": self.noise, "model_error": self.model_error}
        if self.noise:
            out["noise_seed"] = self.noise_seed
        return out


def _integer(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
        raise ConfigurationError(f"{name} must be an integer >= 0, got {value!r}")
    return int(value)


def _number(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ConfigurationError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def perturb(scenario, delay: int = 0, noise: float = 0.0, model_error: float = 0.0,
            noise_seed: int | None = None):
    """``scenario`` with the perturbations (module docstring); unchanged if all three are zero.

    Parameters
    ----------
    scenario
        A :class:`~safetyfilter.harness.scenarios.Scenario`.
    delay, noise, model_error, noise_seed
        As :class:`Perturbation`; ``noise_seed`` defaults to the scenario's ``seed`` (0 if it has none).

    Returns
    -------
    safetyfilter.harness.scenarios.Scenario
        A new scenario whose ``perturbation`` is set, whose plant carries the model error (its
        ``physical_plant``'s, where it has one), and whose ``params`` say both (for report headers);
        ``scenario`` itself if all three are zero.

    Raises
    ------
    ConfigurationError
        For a value out of range, or a model error on a plant without a physical model (``perfect``).
    """
    seed = noise_seed if noise_seed is not None else (scenario.seed if scenario.seed is not None else 0)
    p = Perturbation(delay, noise, model_error, seed)
    if p.none:
        return scenario
    changes = {"perturbation": p, "params": {**dict(scenario.params), "perturbation": p.describe()}}
    if p.model_error:
        physical = scenario.physical_plant
        changes["plant"] = model_error_plant(scenario.plant if physical is None else physical, p.model_error)
        if physical is not None:
            changes["params"]["plant"] = changes["plant"].describe().get("plant", type(physical).__name__)
    return scenario.replace(**changes)


def model_error_plant(plant, fraction: float):
    """A copy of ``plant`` whose physical masses, inertias and damping are ``1 + fraction`` times the nominal
    ones, its controller unchanged (see the module docstring).

    Parameters
    ----------
    plant
        A :class:`~safetyfilter.harness.PDDoubleIntegrator`, :class:`~safetyfilter.harness.ComputedTorquePlant`
        or :class:`~safetyfilter.harness.tracking.StiffCartesianPlant`.
    fraction
        The model error (> -1): the physics are ``1 + fraction`` times the nominal.

    Returns
    -------
    safetyfilter.harness.Plant
        A new plant of the same kind; ``plant`` is unchanged.

    Raises
    ------
    ConfigurationError
        For a plant without a physical model (``perfect``) or one this function does not know.
    """
    from .plants.double_integrator import PDDoubleIntegrator
    from .tracking import StiffCartesianPlant

    s = 1.0 + fraction
    if isinstance(plant, StiffCartesianPlant):
        return plant.with_physics(mass=plant.mass * s, inertia=plant.inertia * s, viscous=plant.viscous * s,
                                  rotational_viscous=plant.rotational_viscous * s)
    if isinstance(plant, PDDoubleIntegrator):
        return PDDoubleIntegrator(
            plant.dt, mass=plant.mass * s, inertia=plant.inertia * s, stiffness=plant.stiffness,
            damping=plant.damping, viscous=plant.viscous * s, rotational_stiffness=plant.rotational_stiffness,
            rotational_damping=plant.rotational_damping, rotational_viscous=plant.rotational_viscous * s,
            force_limit=plant.force_limit, torque_limit=plant.torque_limit)
    # a ComputedTorquePlant exists only once its module (and Pinocchio) is imported: a Cartesian run's plant is
    # told apart without loading them
    ct = sys.modules.get("safetyfilter.harness.plants.computed_torque")
    if ct is not None and isinstance(plant, ct.ComputedTorquePlant):
        return ct.ComputedTorquePlant(plant.robot, kp=plant.kp, kd=plant.kd, torque_limit=plant.torque_limit,
                                      dt=plant.dt, compensate_wrench=plant.compensate_wrench,
                                      integrator=plant.integrator, physics_model=scaled_model(plant.model, s))
    name = (plant.describe().get("plant") if hasattr(plant, "describe") else None) or type(plant).__name__
    raise ConfigurationError(f"model_error needs a tracking robot with a physical model (pd, stiff or "
                             f"computed-torque), got {name!r}")


def scaled_model(model, factor: float):
    """A copy of a Pinocchio model with every body's mass and rotational inertia, and the joint damping, times
    ``factor`` (centres of mass unchanged).

    Parameters
    ----------
    model
        A ``pinocchio.Model``; it is not changed.
    factor
        The scale of the masses, rotational inertias and joint damping.

    Returns
    -------
    pinocchio.Model
        The scaled copy.
    """
    import pinocchio as pin

    out = model.copy()
    for i in range(len(out.inertias)):
        I = out.inertias[i]
        out.inertias[i] = pin.Inertia(I.mass * factor, I.lever.copy(), I.inertia * factor)
    out.damping = np.asarray(model.damping) * factor
    return out


class NoisyMeasurement:
    """The state the filter and the nominal see in a noisy run: the true state plus noise drawn up front.

    ``measure(k, x)`` writes ``x`` plus step ``k``'s noise into one preallocated state and returns it (a few
    in-place ufuncs per step). The noise arrays are ``samples`` (field -> (steps, size)); the orientation's
    ``rotations`` (steps, 4) are the unit quaternions ``exp(r / 2)`` multiplied onto ``x``'s from the left.

    Parameters
    ----------
    state
        A state of the run's type (its fields decide the noise: :data:`NOISE_SCALE`).
    steps
        Steps of the run.
    sigma, seed
        The noise's ``sigma`` and the generator's seed.

    Attributes
    ----------
    samples : dict
        Field name -> (steps, size) noise array (for ``quaternion``: the rotation vectors ``r``, (steps, 3)).
    rotations : numpy.ndarray or None
        (steps, 4) the unit quaternions ``exp(r / 2)``; ``None`` for a state without a quaternion.
    state
        The measured state that :meth:`measure` fills and returns.

    Raises
    ------
    ConfigurationError
        For a state with a field :data:`NOISE_SCALE` does not know.
    """

    def __init__(self, state, steps: int, sigma: float, seed: int):
        fields = state_fields(state)
        unknown = [k for k in fields if k not in NOISE_SCALE]
        if unknown:
            raise ConfigurationError(f"noise: no scaling for the state fields {unknown} of a "
                                     f"{type(state).__name__}; known: {list(NOISE_SCALE)}")
        rng = np.random.default_rng(seed)
        self.samples: dict[str, np.ndarray] = {}
        self.rotations = None
        for name, arr in fields.items():  # drawn in the state's field order: reproducible per seed
            if name == "quaternion":
                r = rng.normal(0.0, sigma * NOISE_SCALE[name], size=(steps, 3))
                self.rotations = _exp_half(r)
                self.samples[name] = r
            else:
                self.samples[name] = rng.normal(0.0, sigma * NOISE_SCALE[name], size=(steps, arr.size))
        # left-multiplication matrices L(p) with p * q = L(p) q: one matrix-vector product per step
        self._left = None if self.rotations is None else _left_matrices(self.rotations)
        self.state = state.copy()
        self._pairs: list = []
        self._source = None

    def measure(self, k: int, x):
        """The measured state of step ``k`` for the true state ``x`` (the same object every call).

        Parameters
        ----------
        k
            The step, ``0 <= k < steps``.
        x
            The true state (not changed).

        Returns
        -------
        object
            ``state``, overwritten with ``x`` plus step ``k``'s noise.
        """
        if x is not self._source:  # pair the arrays once per true-state object
            self._source = x
            mine = state_fields(self.state)
            self._pairs = [(name, arr, mine[name]) for name, arr in state_fields(x).items()]
        for name, src, dst in self._pairs:
            if name == "quaternion":
                np.dot(self._left[k], src, out=dst)
            else:
                np.add(src, self.samples[name][k], out=dst)
        return self.state


def _exp_half(r: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(r, axis=1)
    half = 0.5 * angle
    k = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    out = np.empty((r.shape[0], 4))
    out[:, 0] = np.cos(half)
    out[:, 1:] = k[:, None] * r
    return out


def _left_matrices(p: np.ndarray) -> np.ndarray:
    w, x, y, z = p.T
    return np.ascontiguousarray(np.stack([np.stack([w, -x, -y, -z], 1), np.stack([x, w, -z, y], 1),
                                          np.stack([y, z, w, -x], 1), np.stack([z, -y, x, w], 1)], 1))
