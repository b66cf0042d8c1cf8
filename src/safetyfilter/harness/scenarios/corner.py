"""A push into a corner of the experiment's box: three rows active at once."""

from __future__ import annotations

import numpy as np

from ...systems import CartesianState, CartesianSystem
from ..control import FixedPose, Push, Pushes
from .base import Scenario
from .paper import EXPERIMENT_BOX, TABLE_I, _common_params, admittance, experiment_constraints, plant
from .registry import register

CORNER_START = (0.66, 0.36, -0.39)
"""4 cm inside each of the faces x_max, y_max, z_max."""


@register("corner")
def corner(duration: float = 3.0, force: float = 60.0, plant_kind: str = "pd") -> Scenario:
    """A person pushes the end effector diagonally into the upper corner of the experiment's box.

    Not in the seed; it exercises what the seed's MIMO law (10)-(14) promises: several rows active at once
    (here three, ``x_max``, ``y_max``, ``z_max``, with orthogonal gradients, which the analytic correction (14)
    handles exactly).

    - constraints, admittance (Table I, ``M_p`` = 10 kg, ``M_o`` = 1/3 kg m^2), tracking robot: as ``paper-exp``;
    - reference and start: fixed at (0.66, 0.36, -0.39) m, 4 cm inside each of the three faces, identity
      orientation;
    - human wrench: a push of ``force`` = 60 N along (4, 3, 3.5) / |(4, 3, 3.5)|, i.e. (39, 30, 34) N (ramp up
      0.2-0.6 s, hold 1.6 s, ramp down 0.4 s), so the faces are reached at different times (x, then z, then y)
      and all three hold the pose in the corner for about 1.5 s; against the spring alone the pose would settle
      2.6, 0.9 and 1.7 cm beyond them.

    Parameters
    ----------
    duration
        Simulated seconds.
    force
        The push's magnitude (N).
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
    d = np.array([4.0, 3.0, 3.5])
    f = force * d / np.linalg.norm(d)
    ref = FixedPose(CORNER_START)
    wrench = Pushes([Push(0.2, 0.4, 1.6, 0.4, (*f.tolist(), 0.0, 0.0, 0.0))])
    return Scenario(
        name="corner", description="diagonal push into a corner of the box: three rows active at once",
        dt=dt, duration=duration, system=CartesianSystem(dt), constraints=experiment_constraints(),
        initial_state=CartesianState(CORNER_START), nominal=admittance(ref), reference=ref, wrench=wrench,
        plant=plant(plant_kind, dt), doc=corner.__doc__,
        params={**_common_params(), "plant": plant_kind, "force_N": force, "box": EXPERIMENT_BOX})
