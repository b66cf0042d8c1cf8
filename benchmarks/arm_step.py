"""Step latency of the whole-arm rows on the Panda, compiled core against the numpy engine.

The scene: the Panda with its committed body spheres (``BodySpheres.panda``), an
:class:`~safetyfilter.ArmClearance` against a table (a half-space 10 cm below the base frame: the base's spheres
reach 7 cm below it) and 12 balls around the arm, a :class:`~safetyfilter.SelfClearance` on the default pairs,
and the URDF's joint position and velocity limits (526 rows). The states: a closed loop of 2000 steps (the numpy
engine's command, a nominal command pushing the arm at random, changed every 200 steps), recorded with their
nominal commands and then replayed on each engine, ``step(state, u_nom, out=result)``, gc on and off
(``step_latency.time_engines``): median, p99, p99.9 and max, and each over the numpy engine's with gc on (this
run). The share of replayed steps on which some row binds is printed.

    python benchmarks/arm_step.py [--law reduced] [--backend analytic --backend qp:daqp] [--n 20000]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import safetyfilter as sf
from safetyfilter.harness.report import measurement_header

sys.path.insert(0, str(Path(__file__).resolve().parent))
from step_latency import engine_table, time_engines

T = 1e-3


def scene(robot) -> list:
    """The rows of the benchmark scene (see the module docstring)."""
    body = sf.BodySpheres.panda(robot)
    rng = np.random.default_rng(12)
    angle = rng.uniform(0.0, 2.0 * np.pi, 12)
    radius = rng.uniform(0.35, 0.65, 12)
    centres = np.column_stack([radius * np.cos(angle), radius * np.sin(angle), rng.uniform(0.1, 0.9, 12)])
    balls = sf.Sphere(centres, rng.uniform(0.04, 0.08, 12), gamma=-5.0, keep="out", name="balls")
    table = sf.HalfSpace(normal=[0.0, 0.0, -1.0], offset=[0.1], gamma=-5.0, name="table")
    arm = sf.ArmClearance(body, [table, balls], gamma=-6.0, margin=0.01)
    self_clear = sf.SelfClearance(body, gamma=-6.0, margin=0.005)
    return [arm, self_clear, *sf.joint_limits(robot)]


def record(robot, law: str, backend: str, steps: int) -> list:
    """``(state, u_nom)`` of a closed loop on the numpy engine (copies)."""
    filt = make(robot, law, backend, "numpy")
    rng = np.random.default_rng(5)
    state = robot.state(v=np.zeros(robot.nv))
    out, push = [], np.zeros(robot.nv)
    for k in range(steps):
        if k % 200 == 0:
            push = rng.normal(size=robot.nv) * 15.0
        res = filt.step(state, push)
        out.append((robot.state(q=state.q.copy(), v=state.v.copy()), push.copy()))
        robot.step(state, res.u, out=state)
    return out


def make(robot, law: str, backend: str, engine: str) -> sf.SafetyFilter:
    bounds = {} if backend == "analytic" else {"u_min": robot.u_min, "u_max": robot.u_max}
    return sf.SafetyFilter(scene(robot), law=sf.make_law(law, dt=T), system=robot,
                           backend=sf.backend(backend, **bounds), engine=engine)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--law", default="reduced", help="the law (default reduced)")
    parser.add_argument("--backend", action="append", help="backends (default analytic and qp:daqp)")
    parser.add_argument("--steps", type=int, default=2000, help="closed-loop steps recorded (default 2000)")
    parser.add_argument("--n", type=int, default=20_000, help="steps timed on the compiled engine")
    parser.add_argument("--n-numpy", type=int, default=4_000, help="steps timed on the numpy engine")
    args = parser.parse_args(argv)
    robot = sf.Manipulator.panda(dt=T)
    print("\n".join(measurement_header()))
    for backend in args.backend or ["analytic", "qp:daqp"]:
        states = record(robot, args.law, backend, args.steps)
        filt = make(robot, args.law, backend, "compiled")
        binding = np.mean([filt.step(s, u).binding.any() for s, u in states])
        print(f"\nPanda, {filt.constraints.size} rows ({', '.join(f'{c.name} {c.size}' for c in filt.constraints)}), "
              f"{args.law}, {backend}: {len(states)} closed-loop states replayed, cycled (some row binds on "
              f"{binding:.0%}); times in us; ratios over the numpy engine's with gc on")
        print("\n".join(engine_table(time_engines(lambda e, b=backend: make(robot, args.law, b, e), states,
                                                  args.n, args.n_numpy))))


if __name__ == "__main__":
    main()
