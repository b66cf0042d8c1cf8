"""Step latency of the whole-arm rows on the Panda (numpy engine): ``SafetyFilter.step`` on random states.

Scene: ``BodySpheres.panda`` (24 spheres), an ``ArmClearance`` with the table (every sphere but the base's) and
one with 12 keep-out balls (every sphere), ``SelfClearance`` on the default pairs. Each law and backend is
timed over ``--n`` random admissible states (configurations inside the joint limits where every sphere is
clear of the table, the balls and the other links; joint speeds up to 0.5 rad/s; random nominal commands up to
half the acceleration limits), after warm-up, wall time with ``perf_counter_ns``; the reference, measured in
the same run, is the same filter on the joint limits alone (28 rows). Prints median, p99, p99.9 (us) and the
ratio of the medians.

    PYTHONPATH=src python benchmarks/body_step.py [--n 3000] [--law discrete ...] [--backend analytic ...]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import safetyfilter as sf

T = 1e-3


def scene(robot, rng):
    body = sf.BodySpheres.panda(robot)
    arm_body = sf.BodySpheres(robot, [s for s in body.spheres if s[0] != "panda_link0"])
    balls = sf.Sphere(rng.uniform([-0.8, -0.8, 0.1], [0.8, 0.8, 1.2], (12, 3)), rng.uniform(0.03, 0.1, 12), -2.0,
                      keep="out", name="balls")
    return [sf.ArmClearance(arm_body, sf.HalfSpace([0, 0, -1.0], 0.0, -2.0, name="table"), -2.0, name="table"),
            sf.ArmClearance(body, balls, -2.0), sf.SelfClearance(body, -2.0)]


def time_steps(filt, robot, states, u_noms) -> np.ndarray:
    res = None
    for s, u in zip(states[:200], u_noms[:200], strict=True):  # warm-up
        res = filt.step(s, u, out=res)
    ns = np.empty(len(states))
    for k, (s, u) in enumerate(zip(states, u_noms, strict=True)):
        t0 = time.perf_counter_ns()
        res = filt.step(s, u, out=res)
        ns[k] = time.perf_counter_ns() - t0
    return ns / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=3000)
    parser.add_argument("--law", nargs="+", default=["discrete", "reduced", "ecbf"])
    parser.add_argument("--backend", nargs="+", default=["analytic", "qp:daqp"])
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    robot = sf.Manipulator.panda(dt=T)
    cons = scene(robot, rng)
    limits = sf.joint_limits(robot)
    states = []
    while len(states) < args.n:  # admissible configurations: every sphere clear (h < 0 on every body row)
        q = robot.random_configuration(rng)
        if all((c.value_at(q) < 0).all() for c in cons):
            states.append(robot.state(q, rng.uniform(-0.5, 0.5, 7)))
    u_noms = [rng.uniform(-1, 1, 7) * robot.acceleration_limit * 0.5 for _ in range(args.n)]
    rows = sum(c.size for c in cons) + sum(c.size for c in limits)
    print(f"rows: {' + '.join(f'{c.name} {c.size}' for c in cons)} + joint limits "
          f"{sum(c.size for c in limits)} = {rows}; {args.n} random states, engine numpy")
    print(f"{'law':12s}{'backend':10s}{'median':>9}{'p99':>9}{'p99.9':>9}{'ref med':>9}{'ratio':>7}  statuses")
    for law in args.law:
        for name in args.backend:
            def make(constraints, law=law, name=name):
                be = sf.AnalyticBackend() if name == "analytic" else sf.backend(name, u_min=robot.u_min,
                                                                                u_max=robot.u_max)
                return sf.SafetyFilter(constraints, law=sf.make_law(law, dt=T), backend=be, system=robot,
                                       engine="numpy")
            filt, ref = make([*cons, *limits]), make(limits)
            us, us_ref = time_steps(filt, robot, states, u_noms), time_steps(ref, robot, states, u_noms)
            counts: dict[str, int] = {}
            for s, u in zip(states[:500], u_noms[:500], strict=True):
                st = filt.step(s, u).status.value
                counts[st] = counts.get(st, 0) + 1
            med, med_ref = np.median(us), np.median(us_ref)
            print(f"{law:12s}{name:10s}{med:9.1f}{np.percentile(us, 99):9.1f}{np.percentile(us, 99.9):9.1f}"
                  f"{med_ref:9.1f}{med / med_ref:7.1f}  {counts} (first 500)")


if __name__ == "__main__":
    main()
