"""The Franka Emika Panda: where its URDF is, and the numbers the URDF does not carry.

The URDF comes from the ``example-robot-data`` package (the ``robots`` extra). Its pip wheel has no Python
module: the robot files are data files under ``<site-packages>/cmeel.prefix/share/example-robot-data``, found
here through the package's installed-file list (older installs with an ``example_robot_data`` module are
tried next).

Joint acceleration limits (URDF has none): ``q_dd max = [15, 7.5, 10, 12.5, 15, 20, 20] rad/s^2``, from
Franka's datasheet, "Robot and interface specifications" of the Franka Control Interface documentation
(https://frankaemika.github.io/docs/control_parameters.html), the same values as libfranka's
``franka::kMaxJointAcceleration`` (``rate_limiting.h``). Position, velocity and torque limits are the URDF's
(they match that page: torques 87 Nm on joints 1-4, 12 Nm on 5-7).
"""

from __future__ import annotations

import functools
import importlib.metadata
import math
from pathlib import Path

import numpy as np

EXTRA_HINT = "pip install 'safetyfilter[robots]'"
URDF_SUBPATH = "panda_description/urdf/panda.urdf"
LOCKED_JOINTS = {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
ACCELERATION_LIMIT = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
Q_HOME = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])


def urdf_path(*, refresh: bool = False) -> Path:
    """Path of ``panda.urdf`` in the installed example-robot-data; ``ImportError`` naming the extra if absent.

    Found once per process (the package's file list is long) and looked up again when that file is gone; a
    failure is not remembered. ``refresh=True`` forgets the path found earlier and looks again, e.g. after
    example-robot-data was installed elsewhere or removed in a running session.
    """
    if refresh:
        _locate.cache_clear()
    path = _locate()
    if not path.is_file():  # removed since: look again
        _locate.cache_clear()
        path = _locate()
    return path


@functools.cache
def _locate() -> Path:
    try:
        files = importlib.metadata.files("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        files = None
    for f in files or ():
        if str(f).replace("\\", "/").endswith(URDF_SUBPATH):
            path = Path(f.locate())
            if path.is_file():
                return path
    try:  # layouts that ship a Python module (conda, older wheels)
        from example_robot_data.robots_loader import getModelPath

        root = Path(getModelPath(URDF_SUBPATH))
        for path in (root / URDF_SUBPATH, root / "robots" / URDF_SUBPATH):
            if path.is_file():
                return path
    except (ImportError, OSError, ValueError):
        pass
    raise ImportError("Manipulator.panda() needs the Franka Panda model of the example-robot-data package, "
                      f"which is not installed (or has no {URDF_SUBPATH}): {EXTRA_HINT}")
