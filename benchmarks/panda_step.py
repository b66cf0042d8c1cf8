"""Step latency on the Panda: manipulator kinematics alone, and ``SafetyFilter.step`` on the panda-box rows.

Rows: the seed's experiment box and 9 deg cone on the Panda's TCP plus the URDF's joint position and velocity
limits (6 + 1 + 14 + 14 = 35 rows), as the ``panda-box`` scenario builds them. Two measurements, wall time
with ``perf_counter_ns``, after warm-up:

- *in the run*: the step times ``simulate`` records over the 5 s of ``panda-box`` (the person's random pushes,
  the box faces and the cone met several times), split into steps where no row binds and steps where one
  does;
- *floor*: the same filter in a tight loop at one state (the ready pose, moving, no row near its boundary),
  and the manipulator kinematics alone (pose, twist, ``J``, ``Jdot v``), which every step includes;
- *the engines* (``step_latency.time_engines``): the first law selected, on each backend selected, on the
  compiled and the numpy engine, ``step(state, u_nom, out=result)`` over the states and nominal commands of the run (the
  desired joint states ``simulate`` recorded, cycled in order), gc on and off: median, p99, p99.9 and max over
  ``--engine-n`` steps (default 100,000) on the compiled engine and ``--engine-n-numpy`` (default 20,000) on
  the numpy one, each with its ratio to the numpy engine's with gc on.

    python benchmarks/panda_step.py [--law reduced ...] [--backend analytic ...] [--steps 5000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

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


def engines(sc, law: str, backend: str, n_compiled: int, n_numpy: int) -> list[str]:
    """The engines' table (``step_latency.engine_table``) for one law and backend on the panda-box rows."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from step_latency import engine_table, time_engines

    robot, rows = sc.system, sc.constraints
    traj = sf.simulate(sc, law, backend)
    states = [(robot.state(q=q.copy(), v=v.copy()), u.copy())
              for q, v, u in zip(traj.desired["q"], traj.desired["v"], traj.u_nom, strict=True)]
    bounds = {} if backend == "analytic" else {"u_min": robot.u_min, "u_max": robot.u_max}

    def make(engine):
        return sf.SafetyFilter(rows, law=sf.make_law(law, dt=sc.dt), system=robot,
                               backend=sf.backend(backend, **bounds), engine=engine)

    timings = time_engines(make, states, n_compiled, n_numpy)
    return [f"the engines: {law}, {backend}, step(..., out=result) over the {len(states)} desired states and "
            "nominal commands of the run, cycled; times in us; gc off: gc.disable() for the whole loop; ratios: "
            "over the numpy engine's with gc on (this run)", *engine_table(timings)]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--law", action="append", help="law names (default: every law)")
    parser.add_argument("--backend", action="append", help="backend names (default: every one installed)")
    parser.add_argument("--steps", type=int, default=5000, help="tight-loop steps (default 5000)")
    parser.add_argument("--engine-n", type=int, default=100_000, help="steps on the compiled engine (the engines)")
    parser.add_argument("--engine-n-numpy", type=int, default=20_000, help="steps on the numpy engine")
    parser.add_argument("--no-engines", action="store_true", help="leave out the engines' table")
    args = parser.parse_args(argv)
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
    if not args.no_engines:
        for backend in backends:  # the first law, on every backend selected
            print()
            print("\n".join(engines(sc, laws[0], backend, args.engine_n, args.engine_n_numpy)))


if __name__ == "__main__":
    main()
