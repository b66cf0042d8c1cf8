"""Against the peer: the same rows in CBFpy's public API (the library OSCBF is built on), timed on the same states.

    python benchmarks/cbfpy_compare.py                      # both parts (a few minutes: CBFpy compiles each size)
    python benchmarks/cbfpy_compare.py --part box --quick   # a smoke run
    python benchmarks/cbfpy_compare.py --part arm --sizes 40 200 400 800 --engine auto

CBFpy (PyPI ``cbfpy``, with JAX) is optional (``pip install '.[cbfpy]'``); without it the script says so and
times our side only.

**Part a, the box step.** The Cartesian double integrator (``CartesianSystem``, input ``u = [a; alpha]``, 6) in
the ``paper-exp`` box (``CartesianBox``, 6 rows), law :class:`~safetyfilter.ExponentialCBF` (double pole
-100/s: ``k0 = 1e4``, ``k1 = 200``), no input bounds, backends ``analytic`` and ``qp:daqp`` (``--backend``,
repeatable). On these rows (six axis-aligned faces on the acceleration, identity input map, no input bounds: at
most one face per axis can bind) ``analytic`` returns the QP's optimum in closed form; the script prints how far
its commands are from ``qp:daqp``'s on the states and checks both against the QP's KKT conditions. In CBFpy: a
``CBFConfig`` with state ``z = [p; v]``, ``f = [v; 0]``, ``g = [0; [I 0]]``, the six faces as the
relative-degree-2 barriers ``h_2 = -h`` (CBFpy's sign: ``h >= 0`` safe) and ``alpha = p1 h``, ``alpha_2 = p2 h``.
CBFpy's constraint is ``d/dt(hdot_2 + alpha_2(h_2)) >= -alpha(hdot_2 + alpha_2(h_2))``, i.e. ``b'' + (p1 + p2) b'
+ p1 p2 b >= 0`` with ``b = -h``: our ECBF row ``z <= -k1 hdot - k0 h`` with ``k1 = p1 + p2``, ``k0 = p1 p2``.
Its QP is the strict one (the relaxation off: ``relax_cbf=False`` in cbfpy 0.0.1, ``relax_qp=False`` from 0.0.3
on), objective ``||u - u_des||^2`` (its default), no control bounds: the same QP as ours. The states:
``step_latency``'s ``sample_states`` (positions near and on the faces, moving towards them).

**Part b, the whole arm.** The Panda (``Manipulator.panda()``, input ``u = q_dd``), body spheres on its link
frames (``BodySpheres.panda`` where the package has it, else the placeholder list :data:`PLACEHOLDER_SPHERES`,
said in the output), a table half-space (``z >= 0``), ``N`` keep-out sphere obstacles and self pairs, as
relative-degree-2 rows with the ECBF at OSCBF's gains (``alpha = alpha_2 = 10 h``: poles -10/s, ``k0 = 100``,
``k1 = 20``). Ours: ``ArmClearance`` + ``SelfClearance`` where the package has them, else
:class:`BodyRowsStandIn`, a joint-space constraint of this script (Pinocchio frame Jacobians and their time
variation, the point kinematics of the spec), run by whatever engine our filter resolves (``--engine``;
``filter.engine`` is printed). CBFpy's: :class:`ArmConfig`, whose ``h_2`` computes the sphere centres by forward
kinematics in JAX (:class:`JaxKinematics`) from the same Pinocchio model's joint placements and axes, read
from ``robot.model`` at run time; its ``Lgh`` and ``Lfh`` are JAX's derivatives of that (as in OSCBF). States:
a closed-loop run of our filter (a joint PD to random targets), cycled.

**Timing**: ``time.perf_counter_ns`` around one call, after a warm-up; ours ``step(state, u_nom, out=result)``,
CBFpy ``cbf.safety_filter(z, u_des).block_until_ready()`` on numpy inputs (as OSCBF's ``test_speed`` does), the
compile time (its first call) printed apart. Median, p99, p99.9 and the ratio of each CBFpy statistic to ours.
**Agreement**: ``max |u_ours - u_cbfpy|`` over the states where our step is ``ok`` or ``corrected`` and CBFpy's
QP (``qpax.solve_qp`` on ``cbf.qp_data``, the call its ``safety_filter`` makes) reports convergence, at the
timed tolerance and at ``--check-tol``.
"""

from __future__ import annotations

import argparse
import gc
import importlib.metadata
import inspect
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

import safetyfilter as sf
from safetyfilter.harness.report import measurement_header

HERE = Path(__file__).resolve().parent
DT = 1e-3
BOX_POLES = (-100.0, -100.0)
"""The ECBF's poles on the box: our default law (``k0 = 1e4``, ``k1 = 200``)."""
ARM_POLES = (-10.0, -10.0)
"""The ECBF's poles on the arm rows: OSCBF's examples' ``alpha(h) = alpha_2(h) = 10 h``."""
CBFPY_TOL = 1e-3
"""CBFpy's default ``solver_tol`` (the timed setting)."""
CHECK_TOL = 1e-4
"""The tighter ``solver_tol`` of the agreement check (the QPs are the same if the gap closes with it). On the box
states qpax converged at 1e-4 within 12 of its 30 iterations; at 3e-5 it reached the cap on most states, at 1e-5
on all (cbfpy 0.0.3, qpax 0.1.4)."""
QUANTILES = (("median", 50.0), ("p99", 99.0), ("p99.9", 99.9))
SIZES = (40, 200, 400, 800)
OBSTACLE_RADIUS = 0.05
TABLE_HEIGHT = -0.08
"""The table top (m): below the base link's spheres (BodySpheres.panda: the lowest reaches z = -0.068 m), which would
otherwise start (and stay) through it."""
ROW_GAMMA = -5.0
"""The rows' ``gamma`` (every Constraint needs one; the ECBF does not use it)."""

PLACEHOLDER_SPHERES = (
    ("panda_link0", (0.0, 0.0, 0.06), 0.09),
    ("panda_link1", (0.0, 0.0, -0.19), 0.08),
    ("panda_link1", (0.0, 0.0, -0.06), 0.075),
    ("panda_link2", (0.0, -0.04, 0.0), 0.075),
    ("panda_link2", (0.0, -0.14, 0.0), 0.07),
    ("panda_link3", (0.0, 0.0, -0.12), 0.07),
    ("panda_link3", (0.08, 0.0, 0.0), 0.065),
    ("panda_link4", (0.0, 0.0, 0.0), 0.07),
    ("panda_link4", (-0.08, 0.09, 0.0), 0.065),
    ("panda_link5", (0.0, 0.0, -0.23), 0.065),
    ("panda_link5", (0.0, 0.06, -0.13), 0.05),
    ("panda_link5", (0.0, 0.07, -0.05), 0.05),
    ("panda_link6", (0.0, 0.0, 0.0), 0.065),
    ("panda_link6", (0.088, 0.0, -0.02), 0.055),
    ("panda_link7", (0.0, 0.0, 0.07), 0.055),
    ("panda_link7", (0.04, 0.04, 0.1), 0.04),
    ("panda_hand", (0.0, 0.0, 0.03), 0.05),
    ("panda_hand", (0.0, 0.07, 0.04), 0.035),
    ("panda_hand", (0.0, -0.07, 0.04), 0.035),
    ("panda_hand", (0.0, 0.0, 0.09), 0.03),
)
"""A placeholder body model: spheres ``(frame, offset in the frame, radius)`` on the Panda's link frames, placed
by eye along the links, not fitted to the collision meshes (no cover is claimed). Used until the package ships
``BodySpheres.panda``."""


# ----------------------------------------------------------------------------------------------------------------
# environment


def cbfpy_missing() -> str | None:
    """``None`` if CBFpy and JAX import, else why not (the message printed in place of CBFpy's columns)."""
    try:
        import cbfpy  # noqa: F401
        import jax  # noqa: F401
        import qpax  # noqa: F401
    except ImportError as exc:
        return f"CBFpy is not installed ({exc}); its columns are skipped (pip install '.[cbfpy]')"
    return None


def versions() -> dict[str, str]:
    out = {"safetyfilter": sf.__version__}
    for name in ("numpy", "scipy", "jax", "jaxlib", "cbfpy", "qpax", "pin", "daqp"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def header(args, settings: dict) -> list[str]:
    """qpbenchmark-style: date, machine (CPU, cores), load, versions, then the settings, one ``key: value`` each."""
    lines = [line for line in measurement_header() if line.startswith(("date:", "machine:", "load:"))]
    lines.append(f"python: {platform.python_version()} ({platform.python_implementation()})")
    lines.append("versions: " + ", ".join(f"{k} {v}" for k, v in versions().items()))
    lines += [f"{k}: {v}" for k, v in settings.items()]
    return lines


# ----------------------------------------------------------------------------------------------------------------
# timing


@dataclass
class Timing:
    """Step times (ns) of one side at one problem, with what was measured beside them."""

    name: str
    times_ns: np.ndarray
    extra: dict = field(default_factory=dict)

    def stats_us(self) -> list[float]:
        return [float(np.percentile(self.times_ns, q)) * 1e-3 for _, q in QUANTILES]


def time_calls(call, inputs: list, n: int, warmup: int = 100) -> np.ndarray:
    """``call(*inputs[i % len])`` ``n`` times after ``warmup`` calls, gc off while timing; ns per call."""
    for i in range(warmup):
        call(*inputs[i % len(inputs)])
    times = np.empty(n, dtype=np.int64)
    perf, k = time.perf_counter_ns, len(inputs)
    was = gc.isenabled()
    gc.disable()
    try:
        for i in range(n):
            args = inputs[i % k]
            t0 = perf()
            call(*args)
            times[i] = perf() - t0
    finally:
        if was:
            gc.enable()
    return times


def time_ours(filt: sf.SafetyFilter, states: list, n: int, label: str = "") -> Timing:
    """``filt.step(state, u_nom, out=result)``; named ``ours ({engine})``, or ``ours, {label} ({engine})``."""
    res = filt.new_result()
    step = filt.step

    def call(state, u):
        step(state, u, out=res)

    name = f"ours, {label} ({filt.engine})" if label else f"ours ({filt.engine})"
    return Timing(name, time_calls(call, states, n))


def time_cbfpy(cbf, inputs: list, n: int) -> Timing:
    """CBFpy's jitted ``safety_filter`` on numpy inputs, ``block_until_ready``; the first call (the compile) apart."""
    z0, u0 = inputs[0]
    t0 = time.perf_counter()
    cbf.safety_filter(z0, u0).block_until_ready()
    compile_s = time.perf_counter() - t0
    sf_call = cbf.safety_filter

    def call(z, u):
        sf_call(z, u).block_until_ready()

    return Timing("CBFpy (jit)", time_calls(call, inputs, n), {"compile_s": compile_s})


def table(timings: list[Timing], ref: Timing | None) -> list[str]:
    """Median, p99, p99.9 (us) per side and each over ``ref``'s (the same statistic)."""
    names = [n for n, _ in QUANTILES]
    w = max([24] + [len(t.name) for t in timings])
    head = (f"{'':{w}s} {'steps':>7s} | " + " ".join(f"{n:>8s}" for n in names)
            + (f" | x {ref.name}: " + " ".join(f"{n:>7s}" for n in names) if ref else ""))
    lines = [head, "-" * len(head)]
    for t in timings:
        st = t.stats_us()
        line = f"{t.name:{w}s} {t.times_ns.size:7d} | " + " ".join(f"{v:8.1f}" for v in st)
        if ref is not None:
            line += " | " + " " * (len(ref.name) + 4) + " ".join(
                f"{a / b:7.2f}" for a, b in zip(st, ref.stats_us(), strict=True))
        lines.append(line)
    return lines


# ----------------------------------------------------------------------------------------------------------------
# CBFpy: what both parts share


def strict_kwargs(tol: float) -> dict:
    """CBFConfig keywords for the strict QP (no relaxation) at ``solver_tol=tol``: cbfpy 0.0.1 names the switch
    ``relax_cbf``, later versions ``relax_qp``."""
    from cbfpy import CBFConfig

    params = inspect.signature(CBFConfig.__init__).parameters
    key = "relax_cbf" if "relax_cbf" in params else "relax_qp"
    if key not in params:
        raise RuntimeError(f"this cbfpy's CBFConfig takes neither relax_cbf nor relax_qp: {list(params)}")
    return {key: False, "solver_tol": float(tol)}


def linear_gain(rate: float):
    """A class-K function ``h -> rate h`` (CBFpy's ``alpha`` / ``alpha_2``)."""
    return lambda h: rate * h


def cbfpy_qp(cbf, z, u, tol: float):
    """CBFpy's QP at (z, u) solved as its ``safety_filter`` solves it (``qpax.solve_qp`` on ``cbf.qp_data``):
    ``(u, converged, iterations)``."""
    solve = _SOLVERS.get(tol)
    if solve is None:
        import jax
        import qpax

        solve = _SOLVERS[tol] = jax.jit(lambda P, q, A, b, G, h: qpax.solve_qp(P, q, A, b, G, h, solver_tol=tol))
    x, _s, _z, _y, converged, iters = solve(*cbf.qp_data(z, u))
    return np.asarray(x)[: cbf.m], bool(converged), int(iters)


_SOLVERS: dict = {}
"""``qpax.solve_qp`` jitted per tolerance (the check's calls; compiled once each)."""


def agreement(ours: list, cbf, inputs: list, tol: float) -> dict:
    """``max |u_ours - u_cbfpy|`` over the states where our step is ok/corrected and CBFpy's QP converged."""
    worst, skipped, unconverged, iters, compared = 0.0, {}, 0, [], 0
    for res, (z, u) in zip(ours, inputs, strict=True):
        x, conv, it = cbfpy_qp(cbf, z, u, tol)
        iters.append(it)
        if not conv:
            unconverged += 1
            continue
        if str(res.status) not in ("ok", "corrected"):
            skipped[str(res.status)] = skipped.get(str(res.status), 0) + 1
            continue
        worst = max(worst, float(np.abs(res.u - x).max()))
        compared += 1
    return {"max_du": worst, "unconverged": unconverged, "ours_not_ok": skipped or "none", "states": len(inputs),
            "max_iters": max(iters) if iters else 0, "compared": compared}


# ----------------------------------------------------------------------------------------------------------------
# part a: the box


def box_constraint() -> sf.CartesianBox:
    sys.path.insert(0, str(HERE))
    from step_latency import BOX_LOWER, BOX_UPPER

    return sf.CartesianBox(lower=BOX_LOWER, upper=BOX_UPPER, gamma=-18.0)


BOX_BACKENDS = ("analytic", "qp:daqp")
"""The box part's default backends (``--backend``)."""


def box_filter(engine: str, poles=BOX_POLES, backend: str = "qp:daqp") -> sf.SafetyFilter:
    return sf.SafetyFilter(box_constraint(), law=sf.ExponentialCBF(poles=poles), backend=sf.backend(backend),
                           system=sf.CartesianSystem(dt=DT), engine=engine)


def box_kkt_residual(states: list, results: list, poles=BOX_POLES) -> float:
    """The largest KKT residual of ``results``' commands for ``min ||u - u_nom||^2 s.t. A u + b <= -k1 hdot - k0 h``
    (every row of the box, the bound recomputed here from the rows and the poles, not taken from the filter):
    primal feasibility (scaled by the bound's size), stationarity over the tight rows and the sign of their
    multipliers. About 1e-14 when ``u`` is the QP's optimum."""
    p1, p2 = (-float(x) for x in poles)
    k0, k1 = p1 * p2, p1 + p2
    cs, system = sf.ConstraintSet([box_constraint()]), sf.CartesianSystem(dt=DT)
    worst = 0.0
    for (state, u_nom), res in zip(states, results, strict=True):
        rows = cs.evaluate_state(system, state)
        bound = -k1 * rows.hdot - k0 * rows.h
        scale = max(1.0, float(np.abs(bound).max()))
        slack = rows.A @ res.u + rows.b - bound
        tight = slack >= -1e-9 * scale
        du = res.u - np.asarray(u_nom, float)
        if tight.any():
            lam = np.linalg.lstsq(rows.A[tight].T, -du, rcond=None)[0]
            stat, sign = float(np.abs(rows.A[tight].T @ lam + du).max()), float(max(-lam.min(), 0.0))
        else:
            stat, sign = float(np.abs(du).max()), 0.0
        worst = max(worst, float(slack.max()) / scale, stat, sign)
    return worst


def box_states(n: int, seed: int = 0) -> list[tuple]:
    """``(state, u_nom)``: ``step_latency.sample_states`` (near and on the faces, moving towards them)."""
    sys.path.insert(0, str(HERE))
    from step_latency import sample_states

    return [(s.state, s.u_nom) for s in sample_states(n, seed)]


def box_inputs(states: list) -> list[tuple]:
    """CBFpy's ``(z, u_des)`` for our states: ``z = [p; v]``."""
    return [(np.concatenate([s.position, s.velocity]), np.asarray(u, float).copy()) for s, u in states]


def cbfpy_box(tol: float = CBFPY_TOL, poles=BOX_POLES):
    """The box in CBFpy: ``z = [p; v]`` (6), ``u = [a; alpha]`` (6), the faces as relative-degree-2 barriers."""
    import jax.numpy as jnp
    from cbfpy import CBF, CBFConfig

    box = box_constraint()
    lower, upper = np.asarray(box.lower, float), np.asarray(box.upper, float)
    p1, p2 = (-float(s) for s in poles)
    g = np.zeros((6, 6))
    g[3:, :3] = np.eye(3)

    class BoxConfig(CBFConfig):
        def __init__(self):
            super().__init__(n=6, m=6, **strict_kwargs(tol))

        def f(self, z):
            return jnp.concatenate([z[3:], jnp.zeros(3)])

        def g(self, z):
            return jnp.asarray(g)

        def h_2(self, z):
            return jnp.concatenate([z[:3] - lower, upper - z[:3]])

        def alpha(self, h):
            return p1 * h

        def alpha_2(self, h):
            return p2 * h

    return CBF.from_config(BoxConfig())


def box_results(states: list, backend: str) -> tuple[list, str]:
    """Our results on ``states`` from the engine the timings use (compiled where it runs, else numpy)."""
    try:
        filt = box_filter("compiled", backend=backend)
    except sf.ConfigurationError:
        filt = box_filter("numpy", backend=backend)
    return [filt.step(s, u) for s, u in states], filt.engine


def run_box(args, missing: str | None) -> None:
    states = box_states(args.states, args.seed)
    inputs = box_inputs(states)
    backends = list(dict.fromkeys(args.backend or BOX_BACKENDS))
    print(f"\n## a. the box step: CartesianSystem (dt {DT:g}), CartesianBox (paper-exp, 6 rows), ExponentialCBF "
          f"(poles {BOX_POLES}), {', '.join(backends)}; {len(states)} states (step_latency.sample_states, seed "
          f"{args.seed})\n")
    timings, ours, compiled = [], {}, {}
    for backend in backends:
        for engine in ("compiled", "numpy"):
            try:
                filt = box_filter(engine, backend=backend)
            except sf.ConfigurationError as exc:
                print(f"(no {engine} engine for {backend}: {exc})")
                continue
            t = time_ours(filt, states, args.n if engine == "compiled" else args.n_slow, label=backend)
            timings.append(t)
            if engine == "compiled" or backend not in compiled:
                compiled[backend] = t  # the reference of this backend's ratio: compiled where it runs
    n_check = min(args.check, len(states))
    for backend in backends:
        ours[backend] = box_results(states[:n_check], backend)
    checked = states[:n_check]
    for backend, (results, engine) in ours.items():
        statuses: dict = {}
        for r in results:
            statuses[str(r.status)] = statuses.get(str(r.status), 0) + 1
        print(f"{backend} ({engine}) over {n_check} states: statuses {statuses}; KKT residual of its commands for "
              f"min ||u - u_nom||^2 s.t. A u + b <= -k1 hdot - k0 h (all 6 rows): "
              f"{box_kkt_residual(checked, results):.1e}")
    names = list(ours)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            ra, rb = ours[a][0], ours[b][0]
            du = max(float(np.abs(x.u - y.u).max()) for x, y in zip(ra, rb, strict=True))
            same = sum(str(x.status) == str(y.status) for x, y in zip(ra, rb, strict=True))
            print(f"{a} vs {b}: max |du| = {du:.1e} m/s^2 over {n_check} states, the same status on {same}")
    agreements = {}
    if missing:
        print(missing)
    else:
        cbf = cbfpy_box()
        t = time_cbfpy(cbf, inputs, args.n_slow)
        timings.append(t)
        tight_cbf = cbfpy_box(tol=args.check_tol)
        print(f"CBFpy compile (first call): {t.extra['compile_s']:.2f} s")
        for backend, (results, engine) in ours.items():
            for tol, c in ((CBFPY_TOL, cbf), (args.check_tol, tight_cbf)):
                a = agreement(results, c, inputs[:n_check], tol)
                agreements.setdefault(backend, {})[tol] = a
                print(f"agreement, {backend} ({engine}), CBFpy solver_tol {tol:g}: max |u_ours - u_cbfpy| = "
                      f"{a['max_du']:.2e} m/s^2 over {a['states']} states ({a['unconverged']} with CBFpy "
                      f"unconverged; our steps with another status left out: {a['ours_not_ok']}; CBFpy "
                      f"iterations up to {a['max_iters']})")
    binding = np.mean([r.binding.any() for r in next(iter(ours.values()))[0]]) if ours else float("nan")
    print(f"share of states with a binding row (ours): {binding:.0%}\n")
    ref = compiled.get(backends[0])
    print(f"times in us; ratios: each statistic over {ref.name if ref else '-'} in this run")
    print("\n".join(table(timings, ref)))
    if not missing:
        cb = timings[-1]
        print("\nsummary: CBFpy (jit) over ours, per backend (each statistic over the same of ours, this run)")
        print(f"{'ours':28s} | {'median':>7s} {'p99':>7s} {'p99.9':>7s} | max |du| vs CBFpy at tol "
              f"{CBFPY_TOL:g} (states compared)")
        for backend in backends:
            t = compiled.get(backend)
            if t is None:
                continue
            r = [c / o for c, o in zip(cb.stats_us(), t.stats_us(), strict=True)]
            a = agreements[backend][CBFPY_TOL]
            print(f"{t.name:28s} | " + " ".join(f"{x:6.2f}x" for x in r)
                  + f" | {a['max_du']:.1e} m/s^2 ({a['compared']})")


# ----------------------------------------------------------------------------------------------------------------
# part b: the whole arm


def body_spheres(robot) -> tuple[list, str]:
    """``(frame, offset, radius)`` list and where it came from: the package's ``BodySpheres.panda`` if it has
    one, else :data:`PLACEHOLDER_SPHERES`."""
    body_cls = getattr(sf, "BodySpheres", None)
    if body_cls is not None and hasattr(body_cls, "panda"):
        body = body_cls.panda(robot)
        return [(f, np.asarray(o, float), float(r)) for f, o, r in body.spheres], "sf.BodySpheres.panda"
    return ([(f, np.asarray(o, float), float(r)) for f, o, r in PLACEHOLDER_SPHERES],
            f"placeholder: {len(PLACEHOLDER_SPHERES)} spheres of this script (PLACEHOLDER_SPHERES, placed by eye, "
            "not fitted to the meshes): the package has no BodySpheres.panda yet")


def link_chain_index(model, frame_name: str) -> int:
    """The index of the joint that moves the frame (0: the base)."""
    return int(model.frames[model.getFrameId(frame_name)].parentJoint)


def default_pairs(robot, spheres: list, margin: float = 0.0) -> np.ndarray:
    """Self pairs: spheres on links at least two joints apart in the chain (not adjacent, not the same) and
    apart at the robot's home configuration (distance > r_i + r_j + margin). (P, 2) int."""
    joints = np.array([link_chain_index(robot.model, f) for f, _, _ in spheres])
    centres = sphere_positions(robot, spheres, robot.q_home)
    radii = np.array([r for _, _, r in spheres])
    out = []
    for i in range(len(spheres)):
        for j in range(i + 1, len(spheres)):
            apart = np.linalg.norm(centres[i] - centres[j]) > radii[i] + radii[j] + margin
            if abs(joints[i] - joints[j]) >= 2 and apart:
                out.append((i, j))
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def sphere_positions(robot, spheres: list, q) -> np.ndarray:
    """World centres (n, 3) by Pinocchio's frame placements (the reference of the JAX kinematics)."""
    import pinocchio as pin

    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.asarray(q, float))
    out = np.empty((len(spheres), 3))
    for k, (frame, offset, _) in enumerate(spheres):
        M = data.oMf[model.getFrameId(frame)]
        out[k] = M.rotation @ offset + M.translation
    return out


@dataclass
class ArmScene:
    """The obstacles and pairs of one problem size: ``rows = n (table) + N n (balls) + P (pairs)``."""

    spheres: list
    balls: np.ndarray  # (N, 3) centres
    ball_radii: np.ndarray  # (N,)
    pairs: np.ndarray  # (P, 2)
    table_height: float = TABLE_HEIGHT

    @property
    def size(self) -> int:
        n = len(self.spheres)
        return n + len(self.balls) * n + len(self.pairs)


def arm_scene(robot, spheres: list, pairs: np.ndarray, target: int, seed: int = 0) -> ArmScene:
    """About ``target`` rows: the table, then ``N`` balls (every sphere against each), then self pairs.

    Up to ``n + P`` rows: the table and the first ``target - n`` pairs; beyond, all pairs and
    ``N = round((target - P) / n) - 1`` balls. Balls: radius :data:`OBSTACLE_RADIUS`, centres drawn in a region
    around the arm (x in [-0.3, 0.8], y in [-0.7, 0.7], z in [0.1, 1.1]), kept only if clear of every body
    sphere at home by 5 cm (the run starts there).
    """
    n, P = len(spheres), len(pairs)
    if target <= n + P:
        N, used = 0, pairs[: max(target - n, 0)]
    else:
        N, used = max(round((target - P) / n) - 1, 0), pairs
    rng = np.random.default_rng(seed)
    home = sphere_positions(robot, spheres, robot.q_home)
    radii = np.array([r for _, _, r in spheres])
    balls = []
    while len(balls) < N:
        c = rng.uniform([-0.3, -0.7, 0.1], [0.8, 0.7, 1.1])
        if np.all(np.linalg.norm(home - c, axis=1) > radii + OBSTACLE_RADIUS + 0.05):
            balls.append(c)
    return ArmScene(spheres, np.array(balls).reshape(-1, 3), np.full(N, OBSTACLE_RADIUS), used)


class BodyRowsStandIn(sf.Constraint):
    """The whole-arm rows as a joint-space constraint of this script (until the package has ``ArmClearance``).

    Per sphere ``i`` on frame ``f`` with offset ``o``: ``r = R_f o``, ``p = p_f + r``, with the frame's
    LOCAL_WORLD_ALIGNED Jacobian ``[J_v; J_w]`` and classical drift ``[a_f; alpha_f] = dJ v``:
    ``J_p = J_v - [r]x J_w``, ``pdot = J_p v``, ``drift_p = a_f + alpha_f x r + w x (w x r)``.
    Rows (``h <= 0`` safe), table first, then each ball (every sphere), then the pairs:

    - table ``s . p <= d`` (``s = -e_z``, ``d = -height``): ``h = s . p + r_i - d``, ``A = s J_p``,
      ``b = s . drift_p``;
    - keep-out distance (ball ``c``, or pair ``p_j``): ``delta``, ``rho = |delta|``, ``n = delta / rho``,
      ``h = R' - rho``, ``hdot = -n . ddelta``, ``A = -n J``, ``b = -n . ddrift - (|ddelta|^2 - (n . ddelta)^2) / rho``
      (at ``rho = 0``: ``n = e_x``, the term dropped).
    """

    space = "joint"

    def __init__(self, robot, scene: ArmScene):
        import pinocchio as pin

        n = len(scene.spheres)
        labels = ([f"table.{i}" for i in range(n)]
                  + [f"ball{k}.{i}" for k in range(len(scene.balls)) for i in range(n)]
                  + [f"self.{i}-{j}" for i, j in scene.pairs])
        super().__init__(scene.size, ROW_GAMMA, 2, labels, "body")
        self._model = robot.model
        self._data = robot.model.createData()
        self._lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        self._pin = pin
        frames = [self._model.getFrameId(f) for f, _, _ in scene.spheres]
        self._frames = sorted(set(frames))
        self._which = np.array([self._frames.index(f) for f in frames])
        self._offsets = np.array([o for _, o, _ in scene.spheres])
        self._radii = np.array([r for _, _, r in scene.spheres])
        self._balls, self._ball_r = scene.balls.copy(), scene.ball_radii.copy()
        self._pairs = scene.pairs.copy()
        self._height = float(scene.table_height)

    def point_kinematics(self, q, v):
        """World centres ``P`` (n, 3), velocities (n, 3), drifts (n, 3) and Jacobians ``J_p`` (n, 3, nv)."""
        pin, model, data = self._pin, self._model, self._data
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        nf = len(self._frames)
        pf, Rf = np.empty((nf, 3)), np.empty((nf, 3, 3))
        J, dJ = np.empty((nf, 6, model.nv)), np.empty((nf, 6, model.nv))
        for k, fid in enumerate(self._frames):
            M = pin.updateFramePlacement(model, data, fid)
            pf[k], Rf[k] = M.translation, M.rotation
            J[k] = pin.getFrameJacobian(model, data, fid, self._lwa)
            dJ[k] = pin.getFrameJacobianTimeVariation(model, data, fid, self._lwa)
        w_of = self._which
        r = np.einsum("nij,nj->ni", Rf[w_of], self._offsets)
        Jv, Jw = J[w_of, :3], J[w_of, 3:]
        Jp = Jv - np.cross(r[:, :, None], Jw, axis=1)
        acc = dJ[w_of] @ v
        w = Jw @ v
        drift = acc[:, :3] + np.cross(acc[:, 3:], r) + np.cross(w, np.cross(w, r))
        return pf[w_of] + r, Jp @ v, drift, Jp

    @staticmethod
    def _distance_rows(delta, ddelta, ddrift, dJ, reach, h, hdot, A, b):
        rho = np.linalg.norm(delta, axis=1)
        safe = rho > 0
        nrm = np.where(safe[:, None], delta / np.where(safe, rho, 1.0)[:, None], [1.0, 0.0, 0.0])
        nd = np.einsum("ij,ij->i", nrm, ddelta)
        h[:] = reach - rho
        hdot[:] = -nd
        A[:] = -np.einsum("ij,ijk->ik", nrm, dJ)
        curv = np.where(safe, (np.einsum("ij,ij->i", ddelta, ddelta) - nd**2) / np.where(safe, rho, 1.0), 0.0)
        b[:] = -np.einsum("ij,ij->i", nrm, ddrift) - curv

    def evaluate(self, kin, h, hdot, A, b) -> None:
        P, V, D, Jp = self.point_kinematics(kin.q, kin.qd)
        n = P.shape[0]
        # the table: -z <= -height, grown by each sphere's radius
        h[:n] = -P[:, 2] + self._radii + self._height
        hdot[:n] = -V[:, 2]
        A[:n] = -Jp[:, 2]
        b[:n] = -D[:, 2]
        k = n
        for c, R in zip(self._balls, self._ball_r, strict=True):
            sl = slice(k, k + n)
            self._distance_rows(P - c, V, D, Jp, R + self._radii, h[sl], hdot[sl], A[sl], b[sl])
            k += n
        if len(self._pairs):
            i, j = self._pairs[:, 0], self._pairs[:, 1]
            sl = slice(k, k + len(i))
            self._distance_rows(P[i] - P[j], V[i] - V[j], D[i] - D[j], Jp[i] - Jp[j],
                                self._radii[i] + self._radii[j], h[sl], hdot[sl], A[sl], b[sl])

    def prepare(self, A, b) -> None:
        """Nothing is constant: every row is written each step."""


def arm_constraints(robot, scene: ArmScene) -> tuple[list, str]:
    """Our rows for the scene: the package's ``ArmClearance`` + ``SelfClearance`` if it has them, else the
    stand-in; and which."""
    if all(hasattr(sf, name) for name in ("BodySpheres", "ArmClearance", "SelfClearance")):
        body = sf.BodySpheres(robot, scene.spheres)
        table = sf.HalfSpace([[0.0, 0.0, -1.0]], [-scene.table_height], gamma=ROW_GAMMA, name="table")
        obstacles = [table] + [sf.Sphere(c, R, gamma=ROW_GAMMA, keep="out", name=f"ball{k}")
                               for k, (c, R) in enumerate(zip(scene.balls, scene.ball_radii, strict=True))]
        rows = [sf.ArmClearance(body, obstacles, gamma=ROW_GAMMA)]
        if len(scene.pairs):
            rows.append(sf.SelfClearance(body, gamma=ROW_GAMMA, pairs=scene.pairs))
        return rows, "sf.ArmClearance + sf.SelfClearance"
    return [BodyRowsStandIn(robot, scene)], "BodyRowsStandIn (this script's joint-space constraint, numpy)"


def arm_filter(robot, scene: ArmScene, engine: str) -> tuple[sf.SafetyFilter, str]:
    rows, which = arm_constraints(robot, scene)
    filt = sf.SafetyFilter(rows, law=sf.ExponentialCBF(poles=ARM_POLES), backend=sf.backend("qp:daqp"),
                           system=robot, engine=engine)
    return filt, which


class JaxKinematics:
    """Sphere centres by forward kinematics in JAX, from a Pinocchio model's joint placements and axes.

    Read from ``model`` at construction: per joint ``j`` its parent, ``jointPlacements[j]`` (rotation, translation)
    and its motion axis (revolute about x, y, z or an unaligned axis; any other joint is refused), and per
    sphere the frame's parent joint and placement, folded into an offset in the joint's frame. Then
    ``oMj = oM(parent) * placement_j * Rot(axis, q_j)`` and ``p = oMj * offset``.
    """

    AXES: ClassVar[dict] = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0),
                            "JointModelRZ": (0.0, 0.0, 1.0)}

    def __init__(self, model, spheres: list):
        self.joints = []  # (parent, R, t, axis, idx_q)
        for j in range(1, model.njoints):
            jm = model.joints[j]
            kind = jm.shortname()
            if kind in self.AXES:
                axis = np.array(self.AXES[kind])
            elif kind == "JointModelRevoluteUnaligned":
                axis = np.asarray(jm.extract().axis, float)
            else:
                raise ValueError(f"joint {model.names[j]!r} is a {kind}: JaxKinematics takes revolute joints only")
            M = model.jointPlacements[j]
            self.joints.append((int(model.parents[j]), np.array(M.rotation), np.array(M.translation), axis,
                                int(jm.idx_q)))
        self.sphere_joint, offsets = [], []
        for frame, offset, _ in spheres:
            fr = model.frames[model.getFrameId(frame)]
            self.sphere_joint.append(int(fr.parentJoint))
            offsets.append(np.array(fr.placement.rotation) @ np.asarray(offset, float)
                           + np.array(fr.placement.translation))
        self.sphere_joint = np.array(self.sphere_joint)
        self.offsets = np.array(offsets)

    def positions(self, q):
        """(n, 3) world centres at ``q`` (a JAX function of ``q``)."""
        import jax.numpy as jnp

        Rs, ts = [jnp.eye(3)], [jnp.zeros(3)]
        for parent, R, t, axis, iq in self.joints:
            Rj = rotation(axis, q[iq])
            Rp, tp = Rs[parent], ts[parent]
            Rs.append(Rp @ (R @ Rj))
            ts.append(Rp @ t + tp)
        R_all, t_all = jnp.stack(Rs), jnp.stack(ts)
        sj = self.sphere_joint
        return jnp.einsum("nij,nj->ni", R_all[sj], self.offsets) + t_all[sj]


def rotation(axis: np.ndarray, angle):
    """Rodrigues' rotation about a unit ``axis`` by ``angle`` (JAX)."""
    import jax.numpy as jnp

    K = jnp.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return jnp.eye(3) + jnp.sin(angle) * K + (1.0 - jnp.cos(angle)) * (K @ K)


def cbfpy_arm(robot, scene: ArmScene, tol: float = CBFPY_TOL, poles=ARM_POLES):
    """The scene in CBFpy: ``z = [q; v]`` (2 nv), ``u = q_dd`` (nv), ``h_2 = -h`` of our rows, in our order."""
    import jax.numpy as jnp
    from cbfpy import CBF, CBFConfig

    fk = JaxKinematics(robot.model, scene.spheres)
    nq, nv = robot.nq, robot.nv
    radii = np.array([r for _, _, r in scene.spheres])
    balls, ball_r = scene.balls.copy(), scene.ball_radii.copy()
    pi, pj = scene.pairs[:, 0].copy(), scene.pairs[:, 1].copy()
    height = float(scene.table_height)
    p1, p2 = (-float(s) for s in poles)
    g = np.vstack([np.zeros((nq, nv)), np.eye(nv)])

    class ArmConfig(CBFConfig):
        def __init__(self):
            super().__init__(n=nq + nv, m=nv, **strict_kwargs(tol))

        def f(self, z):
            return jnp.concatenate([z[nq:], jnp.zeros(nv)])

        def g(self, z):
            return jnp.asarray(g)

        def h_2(self, z):
            P = fk.positions(z[:nq])
            parts = [P[:, 2] - radii - height]
            if len(balls):
                d = jnp.linalg.norm(P[None, :, :] - balls[:, None, :], axis=2)
                parts.append((d - (ball_r[:, None] + radii[None, :])).reshape(-1))
            if len(pi):
                parts.append(jnp.linalg.norm(P[pi] - P[pj], axis=1) - (radii[pi] + radii[pj]))
            return jnp.concatenate(parts)

        def alpha(self, h):
            return p1 * h

        def alpha_2(self, h):
            return p2 * h

    return CBF.from_config(ArmConfig()), fk


def arm_states(robot, filt: sf.SafetyFilter, n: int, seed: int = 0) -> list[tuple]:
    """``(state, u_nom)`` of a closed-loop run of ``filt``: a joint PD (kp 100, kd 20) to a random target in the
    joint limits, a new one every 0.3 s, from home."""
    rng = np.random.default_rng(seed)
    state = robot.state()
    out = []
    target = robot.random_configuration(rng, margin=0.2)
    for k in range(n):
        if k and k % 300 == 0:
            target = robot.random_configuration(rng, margin=0.2)
        u_nom = 100.0 * (target - state.q) - 20.0 * state.v
        out.append((robot.state(q=state.q.copy(), v=state.v.copy()), u_nom))
        res = filt.step(state, u_nom)
        state = robot.step(state, res.u)
    return out


def run_arm(args, missing: str | None) -> None:
    robot = sf.Manipulator.panda(dt=DT)
    spheres, source = body_spheres(robot)
    pairs = default_pairs(robot, spheres)
    print(f"\n## b. the whole arm: Panda ({robot.nv} joints, u = q_dd), ExponentialCBF (poles {ARM_POLES}), "
          f"qp:daqp, no input bounds\n")
    print(f"body spheres: {source}")
    print(f"self pairs: {len(pairs)} (links >= 2 joints apart, apart at home); table z >= {TABLE_HEIGHT}; balls of "
          f"radius {OBSTACLE_RADIUS} m")
    fk_err = None
    if not missing:
        fk_err = fk_check(robot, spheres, 50, args.seed)
        print(f"JAX forward kinematics vs Pinocchio's frame placements, 50 random q: max error {fk_err:.1e} m")
    rows_out = []
    for target in args.sizes:
        scene = arm_scene(robot, spheres, pairs, target, args.seed)
        try:
            filt, which = arm_filter(robot, scene, args.engine)
        except sf.ConfigurationError as exc:
            print(f"{target} rows: our filter refuses engine={args.engine!r}: {exc}")
            continue
        states = arm_states(robot, arm_filter(robot, scene, "numpy")[0], args.arm_states, args.seed)
        results = [filt.step(s, u) for s, u in states]
        statuses = {}
        for r in results:
            statuses[str(r.status)] = statuses.get(str(r.status), 0) + 1
        binding = np.mean([r.binding.any() for r in results])
        print(f"\n{scene.size} rows ({len(scene.spheres)} table + {len(scene.balls)} balls x {len(scene.spheres)} "
              f"+ {len(scene.pairs)} pairs); ours: {which}, filter.engine = {filt.engine!r}; "
              f"{len(states)} closed-loop states, binding {binding:.0%}, statuses {statuses}")
        timings = [time_ours(filt, states, args.n_arm)]
        line = {"rows": scene.size, "ours": timings[0].stats_us(), "engine": filt.engine}
        if not missing:
            cbf, _ = cbfpy_arm(robot, scene)
            inputs = [(np.concatenate([s.q, s.v]), np.asarray(u, float).copy()) for s, u in states]
            t = time_cbfpy(cbf, inputs, args.n_arm)
            timings.append(t)
            a = agreement(results[: args.check], cbf, inputs[: args.check], CBFPY_TOL)
            print(f"CBFpy compile {t.extra['compile_s']:.1f} s; max |u_ours - u_cbfpy| {a['max_du']:.2e} rad/s^2 at "
                  f"solver_tol {CBFPY_TOL:g} over {a['states']} states ({a['unconverged']} unconverged, CBFpy "
                  f"iterations up to {a['max_iters']}; ours with another status left out: "
                  f"{a['ours_not_ok']})")
            line.update(cbfpy=t.stats_us(), compile_s=t.extra["compile_s"], max_du=a["max_du"],
                        unconverged=a["unconverged"])
        print("\n".join(table(timings, timings[0])))
        rows_out.append(line)
    if rows_out:
        print("\nsummary: rows | ours median / p99 (us) | CBFpy median / p99 (us) | CBFpy median over ours")
        for r in rows_out:
            c = r.get("cbfpy")
            cb = f"{c[0]:8.1f} / {c[1]:8.1f} | {c[0] / r['ours'][0]:6.2f}x" if c else "skipped"
            print(f"{r['rows']:5d} | {r['ours'][0]:8.1f} / {r['ours'][1]:8.1f} ({r['engine']}) | {cb}")


def fk_check(robot, spheres: list, n: int, seed: int = 0) -> float:
    """Max distance (m) between :class:`JaxKinematics` and Pinocchio's frame placements over ``n`` random q."""
    import jax

    fk = JaxKinematics(robot.model, spheres)
    positions = jax.jit(fk.positions)
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(n):
        q = robot.random_configuration(rng)
        worst = max(worst, float(np.abs(np.asarray(positions(q)) - sphere_positions(robot, spheres, q)).max()))
    return worst


# ----------------------------------------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("box", "arm", "all"), default="all")
    ap.add_argument("--engine", default="auto", help="our engine for the arm rows (auto, compiled, numpy)")
    ap.add_argument("--backend", action="append", default=None,
                    help=f"our backend on the box (repeatable; default {' and '.join(BOX_BACKENDS)})")
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES), help="arm row counts (about)")
    ap.add_argument("--states", type=int, default=5000, help="box states")
    ap.add_argument("--n", type=int, default=100_000, help="timed steps of our compiled box step")
    ap.add_argument("--n-slow", type=int, default=20_000, help="timed steps of our numpy box step and of CBFpy's")
    ap.add_argument("--arm-states", type=int, default=2000, help="closed-loop states per arm size")
    ap.add_argument("--n-arm", type=int, default=5000, help="timed steps per side per arm size")
    ap.add_argument("--check", type=int, default=2000, help="states of the agreement check")
    ap.add_argument("--check-tol", type=float, default=CHECK_TOL, help="CBFpy solver_tol of the tight check")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="a smoke run (few steps, sizes 40 and 200): not for quoting")
    args = ap.parse_args(argv)
    if args.quick:
        args.states, args.n, args.n_slow, args.arm_states, args.n_arm, args.check = 200, 500, 200, 200, 200, 100
        args.sizes = [s for s in args.sizes if s <= 200] or args.sizes[:1]
    missing = cbfpy_missing()
    settings = {
        "part": args.part,
        "timing": "time.perf_counter_ns around one call, 100 warm-up calls, gc off while timing; ours "
                  "step(state, u_nom, out=result); CBFpy safety_filter(z, u_des).block_until_ready() on numpy inputs",
        "cbfpy settings": (f"strict QP (no relaxation), solver_tol {CBFPY_TOL:g} (its default) timed, "
                           f"{args.check_tol:g} in the tight check; objective ||u - u_des||^2, no control bounds"),
        "ours": (f"box: {', '.join(args.backend or BOX_BACKENDS)}; arm: qp:daqp (its defaults); no input bounds; "
                 "ExponentialCBF"),
        "steps": (f"box: {args.n} compiled, {args.n_slow} numpy and CBFpy, over {args.states} states; arm: "
                  f"{args.n_arm} per side over {args.arm_states} states; seed {args.seed}"),
        "cbfpy": "missing" if missing else "installed",
    }
    print("# Against the peer: CBFpy (jit) and safetyfilter on the same rows and states")
    print("\n".join(header(args, settings)))
    if missing:
        print(f"\nSKIPPED the CBFpy side: {missing}")
    if args.part in ("box", "all"):
        run_box(args, missing)
    if args.part in ("arm", "all"):
        run_arm(args, missing)
    return 0


if __name__ == "__main__":
    sys.exit(main())
