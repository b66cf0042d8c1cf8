"""Step latency on the Panda: manipulator kinematics alone, and ``SafetyFilter.step`` on the panda-box rows.

Rows: the seed's experiment box and 9 deg cone on the Panda's TCP plus the URDF's joint position and velocity
limits (6 + 1 + 14 + 14 = 35 rows), as the ``panda-box`` scenario builds them. Two measurements, wall time
with ``perf_counter_ns``, after warm-up:

- *in the run*: the step times ``simulate`` records over the 5 s of ``panda-box`` (the person's random pushes,
  the box faces and the cone met several times), split into steps where no row binds and steps where one
  does;
- *floor*: the same filter in a tight loop at one state (the ready pose, moving, no row near its boundary),
  and the manipulator kinematics alone (pose, twist, ``J``, ``Jdot v``), which every step includes.

    python benchmarks/panda_step.py [--law reduced ...] [--backend analytic ...] [--steps 5000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import safetyfilter as sf
from safetyfilter.harness.report import measurement_header
from safetyfilter.metrics import WARMUP_STEPS


def percentiles(us: np.ndarray) -> str:
    if us.size == 0:
        return f"{'-':>8}{'-':>8}"
    return f"{np.median(us):8.1f}{np.percentile(us, 99):8.1f}"


def tight_loop(fn, steps: int) -> np.ndarray:
    ns = []
    clock = time.perf_counter_ns
    for _ in range(steps):
        t0 = clock()
        fn()
        ns.append(clock() - t0)
    return np.array(ns[steps // 10:]) * 1e-3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--law", action="append", help="law names (default: every law)")
    parser.add_argument("--backend", action="append", help="backend names (default: every one installed)")
    parser.add_argument("--steps", type=int, default=5000, help="tight-loop steps (default 5000)")
    args = parser.parse_args()
    laws = args.law or list(sf.LAW_NAMES)
    backends = args.backend or sf.backend_names()
    sc = sf.scenarios.get("panda-box")
    robot, rows = sc.system, sc.constraints
    state = robot.state(v=np.full(robot.nv, 0.1))
    print("\n".join(measurement_header()))
    print(f"Panda ({robot.frame}), {rows.size} rows (panda-box), median / p99 in us, {sc.steps} steps in the run "
          f"({WARMUP_STEPS} warm-up left out), {args.steps} in the tight loop")
    kin = tight_loop(lambda: robot.kinematics(state), args.steps)
    print(f"{'kinematics alone':<32}{'':16}{'':16}{percentiles(kin)}")
    print(f"{'':<32}{'run, idle':>16}{'run, binding':>16}{'floor':>16}")
    print(f"{'SafetyFilter.step':<32}" + f"{'median':>8}{'p99':>8}" * 3 + "  binding steps")
    for backend in backends:
        for law in laws:
            traj = sf.simulate(sc, law, backend)
            us = traj.step_ns[WARMUP_STEPS:] * 1e-3
            binding = traj.binding[WARMUP_STEPS:].any(axis=1)
            bounds = {} if backend == "analytic" else {"u_min": robot.u_min, "u_max": robot.u_max}  # (14): none
            filt = sf.SafetyFilter(rows, law=sf.make_law(law, dt=sc.dt), system=robot,
                                   backend=sf.backend(backend, **bounds))
            u_nom = np.zeros(robot.nv)
            floor = tight_loop(lambda f=filt, u=u_nom: f.step(state, u), args.steps)
            print(f"{law + ', ' + backend:<32}{percentiles(us[~binding])}{percentiles(us[binding])}"
                  f"{percentiles(floor)}  {binding.mean():.0%}")


if __name__ == "__main__":
    main()
