"""Step latency of ``SafetyFilter.step`` per backend, with accuracy beside speed.

    python benchmarks/step_latency.py            # full run (~1 min on the 2-core development machine)
    python benchmarks/step_latency.py --quick    # fewer steps, for a smoke test
    python benchmarks/step_latency.py --out      # time step(..., out=result), no new result per step
    python benchmarks/step_latency.py --states recorded.npz   # states recorded from a scenario instead

Part 1, the ``paper-exp`` constraint set (box x in [0.57, 0.7], y in [0.13, 0.4], z in [-0.5, -0.35] with gamma
-18, orientation cone about y with max angle 9 deg and gamma -12, two rows: 8 rows), for every backend installed:
median, p99 and max of the wall time of one ``SafetyFilter.step`` (``time.perf_counter_ns``, after a warm-up,
garbage collector off while timing), the ratio of each median to ``qp:daqp``'s measured in the same run, and the
accuracy of the returned ``u``: the largest violation of the active rows it was asked to meet, recomputed
independently from the constraint set (``A u + b - zhat``; for ``analytic`` against its own target ``z``), and
the number of ``inaccurate`` / ``fallback`` / ``overconstrained`` steps.

States: :func:`sample_states` draws positions near and on the box faces, cone angles near the bound and random
velocities, so that a realistic share of steps has active and binding rows (printed). To time states recorded
from a scenario instead, save them with :func:`save_states` (or as an ``.npz`` with the arrays ``position``
(N, 3), ``quaternion`` (N, 4, w first), ``velocity`` (N, 3), ``angular_velocity`` (N, 3), ``u_nom`` (N, 6)) and
pass ``--states FILE``.

Part 1b, the engines (:func:`time_engines`): the same filter (the law chosen, ``analytic``) on the compiled
and the numpy engine (``SafetyFilter(..., engine=...)``), stepped with ``step(state, u_nom, out=result)`` over
the same states in the same order, with the garbage collector on (Python's default) and off
(``gc.disable()`` for the whole loop): median, p99, p99.9 and max over ``--engine-n`` steps (default 100,000)
for the compiled engine and ``--engine-n-numpy`` (default 20,000; its p99.9 and max rest on fewer steps) for
the numpy one, and the ratio of each to the numpy engine's with gc on, measured in the same run.

Part 1b runs for ``analytic`` and ``qp:daqp`` (``--engine-backend`` chooses).

Part 2, scaling: one ``HalfSpace`` with 10, 100 and 1000 rows of which at most 20 can be active (20 planes in a
cone of normals around +x just ahead of the frame, the rest far away), for the fast backends; then the engines'
table (as part 1b) for ``qp:daqp`` on the 1000 rows.

Part 3, a paced loop (``--paced RATE``; only this part runs then): the compiled step (the ``paper-exp`` filter,
the law chosen, each ``--engine-backend``) once per period of a loop paced at ``RATE`` Hz, as a robot's control
loop runs it: each period sleeps (``time.sleep``) until ``--spin-us`` before its deadline, spins on
``time.perf_counter_ns`` until the deadline, then times one ``step(state, u_nom, out=result)``, over
``--paced-n`` periods (default 20,000: 20 s at 1 kHz), gc off and on. Beside it, measured the same way in the
same run, an empty Python call with the step's signature (``empty_call(state, u_nom, out=result)``: the floor of
this machine and of the timing itself), and the same two calls in a tight loop (``--engine-n`` back-to-back
calls, no waiting). Each row: median, p99, p99.9, max and p99.9 / median; the paced rows also how late each
period's timed call started after its deadline (p99.9 and max) and how many periods started after the next
deadline had passed (missed; the deadlines stay on a fixed grid, so the periods a stall passed run back to back
after it). ``--fifo PRIO`` runs the paced loops under ``SCHED_FIFO`` (Linux; root or
CAP_SYS_NICE). Then, for each tight loop, the calls above its p99.9 and above ``--slow-us``
(default 8 us) over its median, and the loop's stalls (iterations, start to start, that long over their median:
an event anywhere in the iteration, not only inside the timed call): how many, how many per ms of wall time, and
the gaps between consecutive ones in wall time (median, and the share within 20 us of a whole number of ms),
which shows a periodic event of the machine if there is one.

Timings compare backends within one run only; the header says on what.
"""

from __future__ import annotations

import argparse
import gc
import importlib.metadata
import os
import platform
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import safetyfilter as sf
from safetyfilter.backends.solvers import SOLVERS, installed_solvers
from safetyfilter.harness.report import measurement_header
from safetyfilter.rotations import quat_exp

BOX_LOWER, BOX_UPPER = np.array([0.57, 0.13, -0.5]), np.array([0.7, 0.4, -0.35])
MAX_ANGLE = np.deg2rad(9.0)
DT = 1e-3
CVXPY_DEFAULT = ("clarabel", "osqp")
OUT = False
"""``--out``: time ``step(state, u_nom, out=result)`` (no new result per step) instead of a new result."""
TARGETS_US = {"analytic": 15.0, "qp:daqp": 25.0, "rows_1000": 100.0}
QUANTILES = (("median", 50.0), ("p99", 99.0), ("p99.9", 99.9), ("max", 100.0))
"""The statistics of the engines' table, as percentiles of the step times."""


@dataclass
class EngineTiming:
    engine: str
    gc: str  # "on" or "off"
    times_ns: np.ndarray

    def stats_us(self) -> list[float]:
        return [float(np.percentile(self.times_ns, q)) * 1e-3 for _, q in QUANTILES]


def time_engines(make_filter, states: list, n_compiled: int, n_numpy: int, warmup: int = 200) -> list[EngineTiming]:
    """``make_filter(engine)`` on each engine, stepped ``step(state, u_nom, out=result)`` over ``states``
    (``(state, u_nom)`` pairs, cycled in order), gc on and gc off (``gc.disable()`` for the whole timed loop).
    A filter whose parts the compiled core does not run gets no compiled row."""
    out = []
    for engine, n in (("numpy", n_numpy), ("compiled", n_compiled)):
        try:
            filt = make_filter(engine)
        except sf.ConfigurationError as exc:
            print(f"(no {engine} engine: {exc})")
            continue
        res = filt.new_result()
        step = filt.step
        for i in range(warmup):
            state, u = states[i % len(states)]
            step(state, u, out=res)
        for mode in ("on", "off"):
            _, times = tight_loop(step, res, states, n, mode, warmup=0)  # (warmed up above, once for both)
            out.append(EngineTiming(engine, mode, times))
    return out


def engine_table(timings: list[EngineTiming]) -> list[str]:
    """Median, p99, p99.9, max (us) per engine and gc mode, and each over the numpy engine's with gc on."""
    ref = next((t for t in timings if t.engine == "numpy" and t.gc == "on"), None)
    names = [name for name, _ in QUANTILES]
    head = (f"{'engine':9s} {'gc':3s} {'steps':>7s} | " + " ".join(f"{n:>7s}" for n in names)
            + " | x numpy gc on: " + " ".join(f"{n:>6s}" for n in names))
    lines = [head, "-" * len(head)]
    for t in timings:
        st = t.stats_us()
        ratio = " ".join(f"{a / b:6.3f}" for a, b in zip(st, ref.stats_us(), strict=True)) if ref else "-"
        lines.append(f"{t.engine:9s} {t.gc:3s} {t.times_ns.size:7d} | " + " ".join(f"{v:7.1f}" for v in st)
                     + " | " + " " * 15 + ratio)
    return lines


def empty_call(state, u_nom, out=None):
    """The step's signature, doing nothing: the baseline of the paced part (the cost of a Python call and of the
    timing around it, and whatever the machine does meanwhile)."""
    return out


def tight_loop(call, out, pairs: list, n: int, gc_mode: str, warmup: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """``call(state, u_nom, out=out)`` ``n`` times back to back over ``pairs`` (cycled), gc ``on`` or ``off`` for
    the loop: ``(start times, durations)`` in ns (``time.perf_counter_ns``)."""
    k = len(pairs)
    for i in range(warmup):
        call(*pairs[i % k], out=out)
    starts, times = np.empty(n, np.int64), np.empty(n, np.int64)
    perf = time.perf_counter_ns
    was = gc.isenabled()
    gc.enable() if gc_mode == "on" else gc.disable()
    try:
        for i in range(n):
            state, u = pairs[i % k]
            t0 = perf()
            call(state, u, out=out)
            t1 = perf()
            starts[i], times[i] = t0, t1 - t0
    finally:
        gc.enable() if was else gc.disable()
    return starts, times


def fifo(priority: int | None):
    """A context manager: the calling thread under ``SCHED_FIFO`` at ``priority`` (Linux, root or CAP_SYS_NICE),
    its policy before restored on exit; ``None``: nothing changes. Raises ``OSError`` where it cannot be set."""
    import contextlib

    @contextlib.contextmanager
    def scope():
        if priority is None:
            yield
            return
        before = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        try:
            yield
        finally:
            os.sched_setscheduler(0, before[0], before[1])

    return scope()


def paced_loop(call, out, pairs: list, n: int, rate_hz: float, spin_ns: int, gc_mode: str,
               warmup: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """``call(state, u_nom, out=out)`` once per period of a loop at ``rate_hz``, ``n`` periods, gc ``on`` or ``off``.

    Period ``i`` has the deadline ``t_start + i T``. It sleeps (``time.sleep``) until ``spin_ns`` before the
    deadline, spins on ``perf_counter_ns`` until the deadline, then times the call. A period that starts after its
    deadline (the previous one overran, or the sleep woke late) times its call at once. The deadlines stay on the
    grid, so after a stall the periods whose deadlines it passed run back to back until the loop is on time again
    (each one late; ``paced_row`` counts those late by a period or more as missed). Returns
    ``(lateness, durations)`` in ns: the timed call's start after its deadline, and its duration.
    """
    k = len(pairs)
    for i in range(warmup):
        call(*pairs[i % k], out=out)
    period = round(1e9 / rate_hz)
    late, times = np.empty(n, np.int64), np.empty(n, np.int64)
    perf, sleep = time.perf_counter_ns, time.sleep
    was = gc.isenabled()
    gc.enable() if gc_mode == "on" else gc.disable()
    try:
        start = perf() + period
        for i in range(n):
            deadline = start + i * period
            wait = deadline - spin_ns - perf()
            if wait > 0:
                sleep(wait * 1e-9)
            while perf() < deadline:
                pass
            state, u = pairs[i % k]
            t0 = perf()
            call(state, u, out=out)
            t1 = perf()
            late[i], times[i] = t0 - deadline, t1 - t0
    finally:
        gc.enable() if was else gc.disable()
    return late, times


def slow_calls(starts: np.ndarray, times: np.ndarray, threshold_ns: float) -> dict:
    """The calls of a tight loop slower than ``threshold_ns``: how many, how many per ms of the loop's wall time,
    and the gaps (ms) between consecutive ones: median, and the share within 20 us of a whole number of ms.

    With ``times`` the loop's start-to-start intervals (``np.diff(starts)``, ``starts[:-1]``) instead, the same
    for the loop's stalls: an event anywhere in an iteration, inside the timed call or not."""
    idx = np.flatnonzero(times > threshold_ns)
    wall_ms = float(starts[-1] + times[-1] - starts[0]) * 1e-6 if starts.size else 0.0
    gaps = np.diff(starts[idx]) * 1e-6
    whole = np.abs(gaps - np.round(gaps)) <= 0.02
    return {"count": int(idx.size), "per_ms": idx.size / wall_ms if wall_ms else float("nan"), "wall_ms": wall_ms,
            "gap_median_ms": float(np.median(gaps)) if gaps.size else float("nan"),
            "gap_whole_ms": float(np.mean(whole & (np.round(gaps) >= 1))) if gaps.size else float("nan"),
            "excess_median_us": float(np.median(times[idx]) - np.median(times)) * 1e-3 if idx.size else float("nan")}


PACED_QUANTILES = (("median", 50.0), ("p99", 99.0), ("p99.9", 99.9), ("max", 100.0))


def paced_row(loop: str, what: str, gc_mode: str, times: np.ndarray, late: np.ndarray | None = None,
              period_ns: int = 0) -> str:
    """One line of part 3's table: the statistics (us), p99.9 / median, and for a paced loop the lateness."""
    st = [float(np.percentile(times, q)) * 1e-3 for _, q in PACED_QUANTILES]
    line = (f"{loop:8s} {what:22s} {gc_mode:3s} {times.size:7d} | " + " ".join(f"{v:7.2f}" for v in st)
            + f" | {st[2] / st[0]:8.2f}")
    if late is not None:
        missed = int((late >= period_ns).sum()) if period_ns else 0
        line += (f" | {np.percentile(late, 99.9) * 1e-3:7.1f} {late.max() * 1e-3:8.1f} {missed:6d}")
    return line


def run_paced(args, cs: sf.ConstraintSet, law_factory, pairs: list) -> None:
    """Part 3: the compiled step and the empty call, paced at ``args.paced`` Hz and in a tight loop."""
    rate, n, spin = float(args.paced), int(args.paced_n), int(args.spin_us * 1e3)
    period = round(1e9 / rate)
    head = (f"{'loop':8s} {'call':22s} {'gc':3s} {'calls':>7s} | " + " ".join(f"{q:>7s}" for q, _ in PACED_QUANTILES)
            + f" | {'p99.9/md':>8s} | {'late p99.9':>7s} {'max':>8s} {'missed':>6s}")
    calls = [("empty call", empty_call, None)]  # (name, call, out)
    for backend in args.engine_backend or ["analytic", "qp:daqp"]:
        try:
            filt = sf.SafetyFilter(cs, law=law_factory(), backend=sf.backend(backend), engine="compiled")
        except sf.ConfigurationError as exc:
            print(f"(no compiled engine for {backend}: {exc})")
            continue
        calls.append((f"step, {backend}", filt.step, filt.new_result()))
    sched = (f"SCHED_FIFO priority {args.fifo} (--fifo; the tight loops: the default policy)" if args.fifo is not None
             else "the default policy (SCHED_OTHER)")
    print(f"\n## paced: the compiled step once per period at {rate:g} Hz ({n} periods), beside an empty call; "
          f"the paced loops under {sched}\n")
    print(f"each period: time.sleep until {args.spin_us:g} us before its deadline, spin to the deadline, time one call "
          f"(perf_counter_ns); tight: {args.engine_n} calls back to back; times in us; late: the timed call's start "
          "after its deadline (us); missed: periods that started after the next deadline\n")
    print(head)
    print("-" * len(head))
    slow = []
    for what, call, out in calls:
        for gc_mode in ("off", "on"):
            starts, times = tight_loop(call, out, pairs, args.engine_n, gc_mode, args.warmup)
            print(paced_row("tight", what, gc_mode, times))
            if gc_mode == "off":
                slow.append((what, starts, times))
        for gc_mode in ("off", "on"):
            with fifo(args.fifo):
                late, times = paced_loop(call, out, pairs, n, rate, spin, gc_mode, args.warmup)
            print(paced_row(f"{rate:g} Hz", what, gc_mode, times, late, period))
    print(f"\nslow calls of the tight loops (gc off): above the loop's p99.9, and above its median + "
          f"{args.slow_us:g} us; stalls: iterations (start to start) over their median + {args.slow_us:g} us; "
          "gaps: between consecutive ones in wall time")
    for what, starts, times in slow:
        iters = np.diff(starts)
        for label, t, st, thr in (
                ("call > p99.9", times, starts, np.percentile(times, 99.9)),
                (f"call > median + {args.slow_us:g}", times, starts, np.median(times) + args.slow_us * 1e3),
                (f"stall > median + {args.slow_us:g}", iters, starts[:-1], np.median(iters) + args.slow_us * 1e3)):
            d = slow_calls(st, t, thr)
            print(f"  {what:18s} {label:20s} ({thr * 1e-3:6.2f} us): {d['count']:5d} in {d['wall_ms']:5.0f} ms "
                  f"({d['per_ms']:.2f}/ms), {d['excess_median_us']:5.1f} us over the median; gaps median "
                  f"{d['gap_median_ms']:.4f} ms, {d['gap_whole_ms']:.0%} within 20 us of a whole number of ms")


def paper_exp() -> sf.ConstraintSet:
    box = sf.CartesianBox(lower=BOX_LOWER, upper=BOX_UPPER, gamma=-18.0)
    cone = sf.OrientationCone(axis=[0, 1, 0], reference=[0, 1, 0], max_angle=MAX_ANGLE, gamma=-12.0)
    return sf.ConstraintSet([box, cone])


@dataclass
class Sample:
    state: sf.CartesianState
    u_nom: np.ndarray


def sample_states(n: int, seed: int = 0) -> list[Sample]:
    """States for ``paper_exp``: most near a face or the cone's bound and moving towards it, some inside.

    Positions: uniform in the box, then one or two coordinates moved to within a few mm of a face (on it, or
    just past it) with the velocity along that axis pointing at the face; cone angles uniform in
    [0.9, 1.02] x max angle for 40% of the states, below 0.9 x max angle otherwise, with an angular velocity that
    tends to open the angle further. About 60% of the steps then have a binding row.
    """
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p = rng.uniform(BOX_LOWER, BOX_UPPER)
        v = rng.normal(0.0, 0.15, 3)
        for ax in rng.choice(3, rng.integers(0, 3), replace=False):  # near or on up to two faces
            upper = rng.random() < 0.5
            depth = rng.uniform(-0.004, 0.0005)  # signed distance to the face: mostly inside
            p[ax] = BOX_UPPER[ax] + depth if upper else BOX_LOWER[ax] - depth
            v[ax] = rng.uniform(0.05, 0.5) * (1 if upper else -1)  # towards the face
        phi = rng.uniform(0.0, 2 * np.pi)
        tilt = np.array([np.cos(phi), 0.0, np.sin(phi)])
        angle = MAX_ANGLE * (rng.uniform(0.9, 1.02) if rng.random() < 0.4 else rng.uniform(0.0, 0.9))
        q = quat_exp(tilt * angle)
        w = rng.normal(0.0, 0.1, 3) + tilt * rng.uniform(0.0, 0.5)  # tends to open the angle further
        out.append(Sample(sf.CartesianState(p, q, v, w), rng.normal(0.0, 3.0, 6)))
    return out


def save_states(path, samples: list[Sample]) -> None:
    """Write samples in the ``--states`` format (for states recorded from a scenario's trajectory)."""
    np.savez(path, position=[s.state.position for s in samples], quaternion=[s.state.quaternion for s in samples],
             velocity=[s.state.velocity for s in samples],
             angular_velocity=[s.state.angular_velocity for s in samples], u_nom=[s.u_nom for s in samples])


def load_states(path) -> list[Sample]:
    d = np.load(path)
    return [Sample(sf.CartesianState(p, q, v, w), u.copy()) for p, q, v, w, u in
            zip(d["position"], d["quaternion"], d["velocity"], d["angular_velocity"], d["u_nom"], strict=True)]


def halfspace_scaling_set(m: int, near: int = 20, seed: int = 1) -> tuple[sf.ConstraintSet, list[Sample]]:
    """``m`` planes: ``near`` of them with normals within 30 deg of +x, 1 cm ahead; the rest 1 m away.

    States: at the origin (+-2 mm) moving along +x at up to 1 m/s, so that most steps have several of the
    near planes active (at most ``near``).
    """
    rng = np.random.default_rng(seed)
    k = min(near, m)
    N = rng.normal(size=(m, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    cone = np.array([1.0, 0.0, 0.0]) + np.tan(np.deg2rad(30)) * rng.uniform(-1, 1, (k, 3)) * [0, 1, 1]
    N[:k] = cone / np.linalg.norm(cone, axis=1, keepdims=True)
    d = np.full(m, 1.0)
    d[:k] = 0.01
    cs = sf.ConstraintSet([sf.HalfSpace(N, d, gamma=-18.0, name=f"planes{m}")])
    samples = []
    for _ in range(2000):
        p = rng.normal(0, 0.002, 3)
        v = np.array([rng.uniform(0.2, 1.0), *rng.normal(0, 0.1, 2)])
        samples.append(Sample(sf.CartesianState(p, velocity=v), rng.normal(0.0, 3.0, 6)))
    return cs, samples


@dataclass
class Timing:
    name: str
    times_ns: np.ndarray
    solve_ns: np.ndarray  # per step: the part spent in the backend (FilterResult.solve_time)
    binding: np.ndarray  # per step: some row binds (the backend has to compute a correction)
    violation: float
    statuses: dict
    active: float
    max_active: int

    def us(self, q: float, binding_only: bool = False) -> float:
        t = self.times_ns[self.binding] if binding_only else self.times_ns
        return float(np.percentile(t, q)) * 1e-3 if t.size else float("nan")

    def median(self, binding_only: bool = False) -> float:
        return self.us(50, binding_only)

    def solve_median(self) -> float:
        t = self.solve_ns[self.binding]
        return float(np.median(t)) * 1e-3 if t.size else float("nan")


def violation_of(rows, res, backend_name: str) -> float:
    """Largest violation of the active rows by ``res.u``, from independently evaluated rows."""
    if not res.active.any():
        return 0.0
    z = rows.A @ res.u + rows.b
    bound = res.z_law if backend_name == "analytic" else res.zhat  # what each backend is asked to meet
    return max(float((z - bound)[res.active].max()), 0.0)


def time_backend(cs: sf.ConstraintSet, name: str, samples: list[Sample], n: int, warmup: int, law_factory,
                 options: dict | None = None) -> Timing:
    filt = sf.SafetyFilter(cs, law=law_factory(), backend=sf.backend(name, **(options or {})))
    system = filt.system
    steps = [samples[i % len(samples)] for i in range(n)]
    for s in steps[:warmup]:
        filt.step(s.state, s.u_nom)
    times = np.empty(n, dtype=np.int64)
    solve = np.empty(n)
    binding = np.zeros(n, bool)
    worst, statuses, active, max_active = 0.0, {}, 0, 0
    perf = time.perf_counter_ns
    step = filt.step
    out = filt.new_result() if OUT else None  # --out: the caller's result, filled in place
    for i, s in enumerate(steps):
        gc.disable()
        t0 = perf()
        res = step(s.state, s.u_nom, out=out)
        t1 = perf()
        gc.enable()
        times[i] = t1 - t0
        solve[i] = res.solve_time * 1e9
        # accuracy, outside the timed region
        rows = cs.evaluate_state(system, s.state)
        worst = max(worst, violation_of(rows, res, name))
        statuses[str(res.status)] = statuses.get(str(res.status), 0) + 1
        na = int(res.active.sum())
        active += na > 0
        binding[i] = res.binding.any()
        max_active = max(max_active, na)
    return Timing(name, times, solve, binding, worst, statuses, active / n, max_active)


def versions() -> str:
    pkgs = ["numpy", "daqp", "proxsuite", "qpsolvers", "osqp", "quadprog", "clarabel", "piqp", "highspy", "scs",
            "cvxpy", "scipy"]
    out = []
    for p in pkgs:
        try:
            out.append(f"{p} {importlib.metadata.version(p)}")
        except importlib.metadata.PackageNotFoundError:
            pass
    return ", ".join(out)


def header(args, law) -> list[str]:
    lines = [
        "# Step latency of SafetyFilter.step",
        f"date: {time.strftime('%Y-%m-%d %H:%M:%S')}",
        *(line for line in measurement_header() if line.startswith(("machine:", "load:"))),
        f"python: {platform.python_version()} ({platform.python_implementation()}); safetyfilter {sf.__version__}",
        f"packages: {versions()}",
        f"law: {law.describe()}; system: CartesianSystem(dt={DT})",
        f"timing: time.perf_counter_ns around one step, {args.warmup} warm-up steps, gc off while timing; "
        f"{args.n} steps per native backend, {args.n_slow} per qpsolvers/cvxpy backend; seed {args.seed}; "
        f"{'step(..., out=result)' if args.out else 'a new result per step'}",
        "solver settings:",
    ]
    for family in ("qp", "cvxpy"):
        for name in installed_solvers(family):
            spec = SOLVERS[family][name]
            soft = f"; slack problem: {spec.soft_settings}" if spec.soft_settings else ""
            lines.append(f"  {family}:{name}: {spec.settings or '(defaults)'}{soft}")
    return lines


def table(timings: list[Timing], ref: Timing | None, accuracy: bool = True) -> list[str]:
    """All steps, then the steps where a row binds (where the backend computes; the others return u_nom)."""
    head = (f"{'backend':16s} | {'all steps: median':>17s} {'p99':>7s} {'max':>7s} {'x daqp':>6s} | "
            f"{'binding: median':>15s} {'p99':>7s} {'max':>7s} {'x daqp':>6s} | {'in backend':>10s} {'x daqp':>6s}")
    if accuracy:
        head += f" | {'max viol':>8s} {'inacc':>5s} {'fallb':>5s} {'overc':>5s}"
    lines = [head, "-" * len(head)]
    for t in timings:
        cells = [f"{t.name:16s}"]
        for b in (False, True):
            r = f"{t.median(b) / ref.median(b):6.2f}" if ref is not None else "     -"
            cells.append(f"{t.median(b):17.1f} {t.us(99, b):7.1f} {t.us(100, b):7.1f} {r}" if not b else
                         f"{t.median(b):15.1f} {t.us(99, b):7.1f} {t.us(100, b):7.1f} {r}")
        r = f"{t.solve_median() / ref.solve_median():6.2f}" if ref is not None else "     -"
        cells.append(f"{t.solve_median():10.1f} {r}")
        if accuracy:
            st = t.statuses
            cells.append(f"{t.violation:8.1e} {st.get('inaccurate', 0):5d} {st.get('fallback', 0):5d} "
                         f"{st.get('overconstrained', 0):5d}")
        lines.append(" | ".join(cells))
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=5000, help="timed steps per native backend (analytic, qp:* but "
                                                         "quadprog and scs)")
    ap.add_argument("--n-slow", type=int, default=1000, help="timed steps per qpsolvers or cvxpy backend")
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", action="store_true", help="time step(..., out=result) (no new result per step)")
    ap.add_argument("--states", type=Path, help="an .npz of recorded states (see the module docstring)")
    ap.add_argument("--backend", action="append", help="only these backends (repeatable)")
    ap.add_argument("--cvxpy", action="append", default=None,
                    help=f"cvxpy solvers to time (repeatable; default {', '.join(CVXPY_DEFAULT)})")
    ap.add_argument("--law", default="reduced", choices=sf.LAW_NAMES)
    ap.add_argument("--no-scaling", action="store_true")
    ap.add_argument("--engine-n", type=int, default=100_000, help="timed steps on the compiled engine (part 1b)")
    ap.add_argument("--engine-n-numpy", type=int, default=20_000, help="timed steps on the numpy engine (part 1b)")
    ap.add_argument("--no-engines", action="store_true", help="leave out part 1b (the engines)")
    ap.add_argument("--engine-backend", action="append", help="backends of part 1b (repeatable; default analytic "
                                                               "and qp:daqp)")
    ap.add_argument("--paced", type=float, default=None, metavar="RATE",
                    help="part 3 only: the compiled step in a loop paced at RATE Hz (e.g. 1000), beside an empty call")
    ap.add_argument("--paced-n", type=int, default=20_000, help="periods per paced loop (part 3)")
    ap.add_argument("--spin-us", type=float, default=200.0, help="part 3: sleep until this long before each "
                                                                  "deadline, then spin")
    ap.add_argument("--fifo", type=int, default=None, metavar="PRIO",
                    help="part 3: run the paced loops under SCHED_FIFO at PRIO (1-99; Linux, root or CAP_SYS_NICE)")
    ap.add_argument("--slow-us", type=float, default=8.0, help="part 3: a tight-loop call this much over its "
                                                                "median counts as slow")
    ap.add_argument("--quick", action="store_true", help="n=500, n-slow=100, engine-n 2000 and 500 (paced-n 500): "
                                                         "a smoke test, not for quoting")
    args = ap.parse_args(argv)
    global OUT
    OUT = args.out
    if args.quick:
        args.n, args.n_slow, args.warmup = 500, 100, 50
        args.engine_n, args.engine_n_numpy, args.paced_n = 2000, 500, 500
    if args.paced is not None and not (np.isfinite(args.paced) and 0 < args.paced <= 1e5):
        ap.error(f"--paced must be a rate in Hz in (0, 100000], got {args.paced!r}")
    if args.paced_n < 1 or args.spin_us < 0 or args.slow_us <= 0:
        ap.error("--paced-n must be >= 1, --spin-us >= 0 and --slow-us > 0")
    if args.fifo is not None:
        if args.paced is None:
            ap.error("--fifo applies to the paced loops: give --paced RATE too")
        if not hasattr(os, "SCHED_FIFO") or not 1 <= args.fifo <= 99:
            ap.error(f"--fifo needs Linux's SCHED_FIFO and a priority in 1..99, got {args.fifo!r}")
        try:
            with fifo(args.fifo):
                pass
        except OSError as exc:
            ap.error(f"--fifo {args.fifo}: SCHED_FIFO cannot be set here ({exc}); run as root or with CAP_SYS_NICE")
    warnings.simplefilter("ignore")  # qpsolvers/cvxpy warn on failed solves; the statuses count them

    def law_factory():
        return sf.make_law(args.law, dt=DT)

    cvx = args.cvxpy if args.cvxpy is not None else [s for s in CVXPY_DEFAULT if s in installed_solvers("cvxpy")]
    names = ["analytic"] + [f"qp:{s}" for s in installed_solvers("qp")] + [f"cvxpy:{s}" for s in cvx]
    if args.backend:
        names = [n for n in names if n in args.backend] or args.backend
    if "qp:daqp" not in names:
        names.insert(0, "qp:daqp")  # the reference of the ratio column
    samples = load_states(args.states) if args.states else sample_states(max(args.n, args.n_slow), args.seed)
    source = f"recorded states from {args.states}" if args.states else "sampled states (sample_states)"

    print("\n".join(header(args, law_factory())))
    if args.paced is not None:
        run_paced(args, paper_exp(), law_factory, [(s.state, s.u_nom) for s in samples])
        return 0
    print(f"\n## paper-exp: box + cone, {paper_exp().size} rows, {len(samples)} {source}\n")
    cs = paper_exp()
    timings = []
    for name in names:
        spec = SOLVERS["qp"].get(name[3:]) if name.startswith("qp:") else None
        native = name == "analytic" or (spec is not None and spec.adapter != "qpsolvers")
        timings.append(time_backend(cs, name, samples, args.n if native else args.n_slow, args.warmup, law_factory))
    by_name = {t.name: t for t in timings}
    daqp = by_name["qp:daqp"]
    print("times in us; 'binding': the steps where a row binds, i.e. where the backend has to compute (the others")
    print("return u_nom through the exact shortcut); 'in backend': median over binding steps of the time spent in the")
    print("backend (FilterResult.solve_time), the rest of a step being rows + law + the filter's checks, the same for")
    print("all backends; 'max viol': largest violation of an active row by the returned u, recomputed from the rows;")
    print("inacc/fallb/overc: steps with status inaccurate/fallback/overconstrained\n")
    print("\n".join(table(timings, daqp)))
    print(f"\nshare of steps with an active row: {daqp.active:.0%}, with a binding row: {daqp.binding.mean():.0%} "
          f"(up to {daqp.max_active} active rows)")

    if not args.no_engines:
        pairs = [(s.state, s.u_nom) for s in samples]
        for backend in args.engine_backend or ["analytic", "qp:daqp"]:
            print(f"\n## the engines: SafetyFilter(paper-exp rows, {args.law}, {backend}, engine=...), step(..., "
                  "out=result)\n")
            eng = time_engines(lambda e, b=backend: sf.SafetyFilter(cs, law=law_factory(), backend=sf.backend(b),
                                                                    engine=e), pairs, args.engine_n,
                               args.engine_n_numpy, args.warmup)
            print(f"times in us over the same {len(pairs)} states cycled in order; gc off: gc.disable() for the "
                  "whole loop; ratios: each statistic over the numpy engine's with gc on (this run)\n")
            print("\n".join(engine_table(eng)))

    scaling = {}
    if not args.no_scaling:
        print("\n## scaling: one HalfSpace with m rows, at most 20 of them can be active\n")
        fast = [n for n in ("analytic", "qp:daqp", "qp:proxqp", "qp:quadprog") if n in names]
        lines = None
        for m in (10, 100, 1000):
            cs_m, samples_m = halfspace_scaling_set(m)
            rows = [time_backend(cs_m, n, samples_m, args.n_slow, args.warmup, law_factory) for n in fast]
            d = next(t for t in rows if t.name == "qp:daqp")
            t_lines = table(rows, d)
            if lines is None:
                lines = ["m     " + t_lines[0], "-" * (6 + len(t_lines[0]))]
            lines += [f"{m:<5d} " + line for line in t_lines[2:]]
            lines.append(f"      (steps with an active row {d.active:.0%}, binding {d.binding.mean():.0%}; "
                         f"up to {d.max_active} active rows)")
            scaling[m] = d
        print("\n".join(lines))
        if not args.no_engines:
            cs_m, samples_m = halfspace_scaling_set(1000)
            print(f"\n## the engines: SafetyFilter(1000 half-spaces, {args.law}, qp:daqp, engine=...), step(..., "
                  "out=result)\n")
            eng = time_engines(lambda e: sf.SafetyFilter(cs_m, law=law_factory(), backend=sf.backend("qp:daqp"),
                                                         engine=e), [(s.state, s.u_nom) for s in samples_m],
                               args.engine_n, args.engine_n_numpy, args.warmup)
            print("\n".join(engine_table(eng)))

    print("\n## targets (development machine; step medians over all steps / over binding steps)\n")
    a = by_name.get("analytic")

    def both(t):
        return f"{t.median():.1f} / {t.median(True):.1f} us"

    checks = []
    if a:
        checks.append((f"analytic <= {TARGETS_US['analytic']:g} us ({paper_exp().size} rows)",
                       [a.median(b) <= TARGETS_US["analytic"] for b in (False, True)], both(a)))
    checks.append((f"qp:daqp <= {TARGETS_US['qp:daqp']:g} us", [daqp.median(b) <= TARGETS_US["qp:daqp"]
                                                                for b in (False, True)], both(daqp)))
    if a:
        r = [daqp.median(b) / a.median(b) for b in (False, True)]
        checks.append(("qp:daqp <= 2x analytic", [x <= 2 for x in r], f"{r[0]:.2f}x / {r[1]:.2f}x"))
    for t in timings:
        if t.name.startswith("cvxpy:"):
            r = [t.median(b) / daqp.median(b) for b in (False, True)]
            checks.append((f"{t.name} >= 40x qp:daqp", [x >= 40 for x in r], f"{r[0]:.0f}x / {r[1]:.0f}x"))
            rb = t.solve_median() / daqp.solve_median()
            checks.append((f"{t.name} >= 40x qp:daqp, time in the backend only", [rb >= 40], f"{rb:.0f}x"))
    if 1000 in scaling:
        d = scaling[1000]
        checks.append((f"qp:daqp, 1000 rows (<= 20 active) <= {TARGETS_US['rows_1000']:g} us",
                       [d.median(b) <= TARGETS_US["rows_1000"] for b in (False, True)], both(d)))
    for what, ok, got in checks:
        verdict = "met" if all(ok) else ("MISSED" if not any(ok) else "met on all steps only")
        print(f"{verdict:>21s}  {what}: {got}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
