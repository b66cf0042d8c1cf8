"""The ``safetyfilter`` command."""

from __future__ import annotations

import argparse
import os
import sys
import textwrap
import time

FORMATS = ("table", "json")

ENGINE_HELP = ("the filter's engine: auto (the compiled core when it runs every part of the filter, else numpy), "
               "compiled (refused for a filter it does not run) or numpy (default: auto); every result records "
               "the one that ran (its engine column)")


def _engine_flag(parser: argparse.ArgumentParser) -> None:
    """``--engine auto|compiled|numpy`` (validated by :func:`check_engine`)."""
    parser.add_argument("--engine", default="auto", metavar="{auto,compiled,numpy}", help=ENGINE_HELP)


def check_engine(value: str) -> None:
    """Refuse an ``--engine`` that is not one of ``safetyfilter.engine.ENGINES`` (``ValueError`` naming them)."""
    from ..engine import ENGINES

    if value not in ENGINES:
        raise ValueError(f"unknown engine {value!r}; choose one of {', '.join(ENGINES)}")


def _parser() -> argparse.ArgumentParser:
    from ..laws import LAW_NAMES

    p = argparse.ArgumentParser(prog="safetyfilter", description="Safety filters for robots: benchmark and runs.")
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command")
    bench = sub.add_parser(
        "bench", help="run the benchmark grid: scenarios x laws x backends; print one summary table",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="output: the default table format prints one summary table (a row per run: switches, the overshoot of "
               "each group of\nrows some run overshoots, violation time, median step time, flagged steps) under a "
               "short header;\n--full prints every table (the command per group of inputs, step time percentiles "
               "and statuses, every\ngroup's overshoot with its row) under the header with every scenario's, law's "
               "and backend's settings;\n--format markdown, csv and json and the files of --out are always full.\n"
               "columns: the table and markdown formats print each column's unit and meaning under the table; "
               "json is an\nobject {title, header, columns, rows} whose 'columns' holds the unit and meaning of "
               "every key; csv\nnames the keys on its first line, and --out writes their units and meanings "
               "beside it as\n<name>.columns.csv. No column mixes units. The overshoot is reported per group "
               "of rows of one unit\n(position rows in mm, orientation and joint position rows in mrad, joint "
               "velocity rows in mrad/s), each\nwith its row. The command's total variation, high-frequency "
               "content and intervention are reported\nper group of inputs of one unit: tv_u_lin, hfc_lin "
               "(m/s^3), intervention_lin (m/s^2) on the Cartesian\nsystem's linear accelerations, tv_u_rot, "
               "hfc_rot (rad/s^3), intervention_rot (rad/s^2) on its angular ones,\n*_joint (rad/s^3, rad/s^2) "
               "on a manipulator's joint accelerations.")
    from .suites import SUITES

    bench.add_argument("--suite", default="default",
                       help=f"a named suite: {', '.join(SUITES)} (default: default; `safetyfilter list` describes "
                            "each)")
    bench.add_argument("--scenario", action="append", help="a scenario to run (repeatable; default: the suite's)")
    bench.add_argument("--law", action="append", help="a law to run (repeatable; default: the suite's)")
    bench.add_argument("--backend", action="append",
                       help="a backend to run (repeatable; default: analytic and every installed qp:* solver)")
    bench.add_argument("--format", default="table",
                       help="table, markdown, csv or json on stdout (default: table: the summary table; the others "
                            "are full)")
    bench.add_argument("--full", action="store_true",
                       help="with the table format: every table and the full header, not the summary table")
    bench.add_argument("--out", metavar="DIR", help="also write <name>.md, .csv, .columns.csv and .json into DIR")
    bench.add_argument("--name", help="file name stem for --out (default: the suite's name)")
    bench.add_argument("--plots", action="store_true",
                       help="with --out: a figure per scenario comparing laws, with the first backend selected "
                            "(overconstrained and saturation: a QP one)")
    bench.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                       help="worker processes of a local Dask cluster (1: in this process; default: the cores); "
                            "quote timings from --jobs 1")
    bench.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                       help="run the grid on this existing Dask cluster instead")
    _engine_flag(bench)
    bench.add_argument("--seed", type=int, help="seed of the scenarios' random parts")
    bench.add_argument("--duration", type=float, help="simulated seconds per run (default: each scenario's)")
    _perturbation_flags(bench, ", in every cell (replaces the suite's perturbations)")
    bench.add_argument("--episodes", type=int, metavar="N",
                       help="N seeded episodes per cell (episode i: seed base + i); tables show mean ± 95%% CI, "
                            "json/csv <metric>_mean and <metric>_ci95 (default: the suite's, else one plain run)")
    bench.add_argument("--per-episode", action="store_true",
                       help="with --episodes: the csv has one line per episode (json always lists them)")
    from .sweep_command import add_parser as add_sweep

    add_sweep(sub)
    sub.add_parser("list", help="scenarios, laws, backends and the solvers installed here")
    run = sub.add_parser("run", help="run one scenario with one law and backend; print its metrics")
    run.add_argument("scenario", help="a registered scenario (paper-sim, paper-exp, corner, ...)")
    run.add_argument("--law", default="discrete",
                     help=f"{', '.join(LAW_NAMES)} (default: discrete, the library's recommended law)")
    run.add_argument("--backend", default=None,
                     help="analytic, qp:<solver>, ... (default: qp:daqp on a scenario with input bounds, such as "
                          "panda-box's joint acceleration limits, which only a QP backend enforces; else analytic)")
    _engine_flag(run)
    run.add_argument("--plot", metavar="FILE", help="save the run's figure (the seed's Figs. 4-9) to FILE")
    run.add_argument("--format", default="table", help="table or json (default: table)")
    run.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's)")
    run.add_argument("--seed", type=int, help="seed of the scenario's random parts (scenarios that have them)")
    run.add_argument("--plant", help="tracking robot: pd, stiff or perfect (Cartesian scenarios), computed-torque or "
                                     "perfect (panda-box); default: the scenario's")
    _perturbation_flags(run, "")
    return p


def _perturbation_flags(parser: argparse.ArgumentParser, scope: str) -> None:
    parser.add_argument("--delay", type=int, metavar="STEPS",
                        help=f"the command reaches the integrator and the robot STEPS control periods late{scope}")
    parser.add_argument("--noise", type=float, metavar="SIGMA",
                        help=f"measurement noise{scope}: SIGMA m on positions, SIGMA rad on orientation and joint "
                             "positions, 10 SIGMA on velocities (seeded)")
    parser.add_argument("--model-error", type=float, metavar="FRACTION",
                        help=f"the robot's masses, inertias and damping times 1 + FRACTION{scope}")


def _perturbations(args) -> dict:
    return {k: v for k, v in (("delay", args.delay), ("noise", args.noise), ("model_error", args.model_error))
            if v is not None}


def _fail(message: str) -> int:
    print(f"safetyfilter: {message}", file=sys.stderr)
    return 2


def _format_value(v) -> str:
    from .report import format_value

    return format_value(v)


def _table(report: dict) -> str:
    meta = report["params"]
    law_params = " ".join(f"{k}={v}" for k, v in meta.get("law_params_used", {}).items())
    plant = meta.get("plant_params", {}).get("plant")
    schema = report["schema"]
    width = max(len(k) for k in report["metrics"])
    units = {k: schema.get(k, {}).get("unit", "") for k in report["metrics"]}
    uw = max(len(u) for u in units.values())
    lines = [f"scenario  {report['scenario']}: {meta.get('description', '')}",
             f"law       {report['law']}  {law_params}".rstrip(),
             f"backend   {report['backend']}",
             f"engine    {report['engine']}",
             f"run       {meta.get('steps')} steps of {meta.get('dt')} s, plant {plant}",
             *([f"perturbed {' '.join(f'{k}={v}' for k, v in meta['perturbation'].items())}"]
               if "perturbation" in meta else []),
             f"result    filtered trajectory {report['summary']['desired']}",
             f"          tracking robot {report['summary']['actual']}",
             "", "metric".ljust(width) + "  " + "value".rjust(10) + "  " + "unit".ljust(uw) + "  meaning"]
    indent = width + 10 + uw + 6
    for k, v in report["metrics"].items():  # meanings wrap within 120 columns
        meaning = textwrap.wrap(schema.get(k, {}).get("meaning", ""), 120 - indent) or [""]
        lines.append(f"{k.ljust(width)}  {_format_value(v).rjust(10)}  {units[k].ljust(uw)}  {meaning[0]}".rstrip())
        lines += [" " * indent + more for more in meaning[1:]]
    body = report.get("body") or {}
    if body:
        lines += ["", "the whole arm: least clearance -h (mm; negative: a penetration), its row and time, per "
                      "constraint and per link (a self row counts for both its links)",
                  f"{'group':16s} {'rows':>5s} {'clearance':>10s}  {'t (s)':>6s}  row"]
        for kind in ("constraints", "links"):
            for g, v in body[kind].items():
                lines.append(f"{g:16s} {v['rows']:5d} {v['clearance'] * 1e3:10.3f}  {v['t']:6.3f}  {v['row']}")
    lines += ["", f"{'row':14s} {'unit':>6s} {'overshoot':>11s} {'actual':>11s} {'bound':>11s} {'switches':>8s}"]
    quiet = 0
    for label, r in report["rows"].items():
        if r.get("body") and r["overshoot"] == 0 and r["overshoot_actual"] == 0:
            quiet += 1  # hundreds of whole-arm rows: the table above has their clearances
            continue
        lines.append(f"{label:14s} {r['unit']:>6s} {r['overshoot']:11.3e} {r['overshoot_actual']:11.3e} "
                     f"{r['bound']:11.3e} {r['switches']:8d}")
    if quiet:
        lines.append(f"({quiet} whole-arm rows never violated are not listed: --format json lists every row)")
    tols = sorted({r["tolerance"] for r in report["rows"].values()})
    tol = f"{tols[0]:.3g}" if len(tols) == 1 else "its own, per row"
    lines += ["", "per row, in the row's SI unit: overshoot = the largest h of the desired (filtered) trajectory "
                  "above the row's", f"tolerance ({tol}; 0 if h never exceeds it: the steps 'recovering' and "
                  "violation_time count), actual = the same", "on the tracking robot's, bound = the Euler bound B "
                  "on the desired one (metrics.penetration_bound), switches =", "flips of its 'correction binds' "
                  "flag"]
    return "\n".join(lines)


def _run(args) -> int:
    import safetyfilter as sf
    from safetyfilter.harness import bench, metrics, report

    if args.scenario not in sf.scenarios.names():
        return _fail(f"unknown scenario {args.scenario!r}; choose one of {', '.join(sf.scenarios.names())}")
    if args.law not in sf.LAW_NAMES:
        return _fail(f"unknown law {args.law!r}; choose one of {', '.join(sf.LAW_NAMES)}")
    if args.format not in FORMATS:
        return _fail(f"unknown format {args.format!r}; choose one of {', '.join(FORMATS)}")
    from . import preflight

    try:  # before the run: a bad --plot path must not cost a simulation
        check_engine(args.engine)
        preflight.duration(args.duration)
        preflight.seed(args.seed)
        if args.plot:
            preflight.figure_file(args.plot)
    except ValueError as exc:
        return _fail(str(exc))
    options = {}
    for key, value in (("duration", args.duration), ("seed", args.seed), ("plant_kind", args.plant)):
        if value is not None:
            options[key] = value
    options.update(_perturbations(args))
    try:
        scenario = sf.scenarios.get(args.scenario, **options)  # validate the options before the run
    except (ValueError, ImportError) as exc:
        return _fail(str(exc))
    if args.backend is None:  # input bounds are enforced by a QP backend only (the analytic one's command is clipped)
        args.backend = "qp:daqp" if scenario.input_bounds is not None else "analytic"
    try:
        sf.backend(args.backend)  # validate the name before the run
    except (ValueError, TypeError, ImportError) as exc:
        return _fail(f"backend {args.backend!r}: {exc}")
    from ..errors import ConfigurationError

    try:
        traj, cell = bench.run_cell(args.scenario, args.law, args.backend, options, engine=args.engine)
    except ConfigurationError as exc:  # e.g. --engine compiled for a filter the compiled core does not run
        return _fail(str(exc))
    row_bound = metrics.trajectory_penetration_bound(traj)
    per_row_switches = (traj.binding[1:] != traj.binding[:-1]).sum(axis=0)
    groups = metrics.row_groups(traj)
    units = [metrics.ROW_GROUPS[g][0] for g in groups]
    tolerance = metrics.row_tolerance(traj)
    rows = {lab: {"unit": unit, "overshoot": d, "overshoot_actual": a, "bound": float(bnd), "switches": int(s),
                  "tolerance": float(t), **({"body": True} if g == "body" else {})}
            for (lab, (d, a)), unit, g, bnd, s, t in zip(metrics.overshoot_by_row(traj).items(), units, groups,
                                                         row_bound, per_row_switches, tolerance, strict=True)}
    body = {"constraints": metrics.body_clearance_by_group(traj, by="constraint"),
            "links": metrics.body_clearance_by_group(traj)} if metrics.body_rows(traj) else {}
    summary = {"desired": metrics.set_summary(traj), "actual": metrics.set_summary(traj, actual=True)}
    meta = dict(traj.meta)
    meta["law_params_used"] = {k: meta[k] for k in ("n", "g", "gamma_min") if k in meta}
    names = ("scenario", "law", "backend", "engine", "error", "overshoot_rows", "body_clearance_links",
             "body_clearance_constraints")
    measured = {k: v for k, v in cell.items() if k not in names}
    if args.plot:
        from safetyfilter.harness.plotting import plot_run

        plot_run(traj, args.plot)
    if args.format == "json":
        schema = bench.schema()
        keys = {k: cell[k] for k in ("scenario", "law", "backend", "engine")}
        print(report.to_json({**keys, **measured, "rows": rows, **({"body": body} if body else {}),
                              "summary": summary, "params": meta,
                              "columns": {k: schema[k] for k in measured if k in schema}}), end="")
    else:
        print(_table({"scenario": cell["scenario"], "law": args.law, "backend": args.backend,
                      "engine": cell["engine"], "metrics": measured,
                      "rows": rows, "body": body, "summary": summary, "params": meta, "schema": bench.schema()}))
    return 0


def _bench(args) -> int:
    from . import bench, report

    if args.format not in report.FORMATS:
        return _fail(f"unknown format {args.format!r}; choose one of {', '.join(report.FORMATS)}")
    if args.jobs < 1:
        return _fail(f"--jobs must be >= 1, got {args.jobs}")
    if args.plots and not args.out:
        return _fail("--plots needs --out DIR (the figures are written there)")
    from . import preflight

    stem = args.name or (args.suite if not (args.scenario or args.law or args.backend) else "bench")
    try:  # everything the grid needs, before its first run
        check_engine(args.engine)
        preflight.duration(args.duration)
        preflight.seed(args.seed)
        preflight.name(stem)
        if args.out:
            preflight.writable_dir(args.out, "--out")
    except ValueError as exc:
        return _fail(str(exc))
    if args.episodes is not None and args.episodes < 1:
        return _fail(f"--episodes must be >= 1, got {args.episodes}")
    if args.per_episode and args.episodes is None:
        return _fail("--per-episode needs --episodes N")
    perturbation = _perturbations(args)
    if perturbation:
        from .perturbations import Perturbation

        try:
            Perturbation(**perturbation)
        except ValueError as exc:
            return _fail(str(exc))
    try:
        suite = bench.suite(args.suite)
        scen, laws, backends = bench.resolve(suite, args.scenario, args.law, args.backend)
    except (ValueError, TypeError, ImportError) as exc:
        return _fail(str(exc))
    skipped, runnable = [], []
    for name in scen:
        ok, why = bench.available(name)
        if ok:
            runnable.append(name)
        else:
            skipped.append(f"{name} ({why})")
            print(f"safetyfilter bench: skipping {name}: {why}", file=sys.stderr)
    duration = args.duration if args.duration is not None else suite.duration
    perturbations = [perturbation] if perturbation else suite.perturbations
    cases = bench.expand(runnable, laws, backends, perturbations, None if args.duration is not None
                         else suite.durations, args.engine)
    # --episodes wins over the suite's counts (per scenario where it has them)
    episodes = args.episodes if args.episodes is not None or suite.episodes is None else \
        [suite.episodes_for(c.scenario) for c in cases]
    if isinstance(episodes, list) and len(set(episodes)) <= 1:
        episodes = episodes[0] if episodes else suite.episodes
    runs = len(cases) * episodes if isinstance(episodes, int) else sum(episodes) if episodes else len(cases)
    shown = episodes if not isinstance(episodes, list) else dict(zip([c.scenario for c in cases], episodes,
                                                                     strict=True))
    jobs = min(args.jobs, max(1, runs))
    bar, progress = bench.progress_bar(runs)
    t0 = time.perf_counter()
    try:
        if bar is not None:
            with bar:
                rows = bench.run_grid(cases, jobs, args.seed, duration, progress, args.scheduler, episodes)
        else:
            rows = bench.run_grid(cases, jobs, args.seed, duration, scheduler=args.scheduler, episodes=episodes)
    except bench.GridInterrupted as stop:  # Ctrl-C: the workers are stopped; print what finished
        head = bench.header(cases, jobs, args.seed, duration, time.perf_counter() - t0, skipped)
        head["interrupted"] = f"Ctrl-C: {len(stop.rows)} of {stop.total} runs finished (shown), nothing written"
        if stop.rows:
            print(bench.render(stop.rows, head, args.format, full=args.full), end="")
        print(f"safetyfilter bench: interrupted, {len(stop.rows)} of {stop.total} runs finished", file=sys.stderr)
        return 130
    except (ValueError, ImportError, OSError) as exc:
        return _fail(str(exc))
    head = bench.header(cases, jobs, args.seed, duration, time.perf_counter() - t0, skipped, shown)
    if args.scheduler:
        head["jobs"] = f"the Dask cluster at {args.scheduler}"
    print(bench.render(rows, head, args.format, per_episode=args.per_episode, full=args.full), end="")
    if args.out:
        try:
            paths = bench.write_outputs(rows, head, args.out, stem)
        except OSError as exc:  # each file is whole or absent (written to a temporary file, then renamed)
            print(f"safetyfilter bench: cannot write the outputs into {args.out} ({exc.strerror or exc}: "
                  f"{exc.filename or args.out}); no partial file is left, the table above is complete",
                  file=sys.stderr)
            return 1
        if args.plots:
            paths += bench.plot_scenarios(runnable, laws, backends, args.out, jobs, args.seed, duration, args.engine)
        print("wrote " + ", ".join(str(p) for p in paths), file=sys.stderr)
    return 0


def _list() -> int:
    import safetyfilter as sf
    from safetyfilter.backends import registry
    from safetyfilter.harness import bench

    print("scenarios:")
    for name in sf.scenarios.names():
        ok, why = bench.available(name)
        desc = sf.scenarios.summary(name) if ok else f"unavailable here: {why}"
        print(f"  {name:16s} {desc}")
    print("laws:")
    for law in sf.LAW_NAMES:
        print(f"  {law:16s} {sf.laws.LAW_DESCRIPTIONS[law]}")
    print("backends (solvers installed here, and how to get the others):")
    print(f"  {'analytic':16s} installed (the closed form (14), no solver)")
    for name, installed, hint in registry.solver_table():
        print(f"  {name:16s} {'installed' if installed else 'not installed: ' + hint}")
    print("suites:")
    for name, suite in bench.SUITES.items():
        print(f"  {name:16s} {suite.description}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the ``safetyfilter`` command (``run``, ``bench``, ``sweep``, ``list``; docs/cli.md).

    Errors in a run (a bad option, a missing extra) are printed as one line on stderr with exit status 2, not
    raised; Ctrl-C outside the runs prints ``safetyfilter: interrupted`` and returns 130; a closed output pipe
    (``safetyfilter list | head -1``) ends it quietly with status 1.

    Parameters
    ----------
    argv
        The arguments after the program name (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: 0 on success, 130 when interrupted, 1 when the output pipe was closed, otherwise the
        subcommand's (non-zero on failure).

    Raises
    ------
    SystemExit
        From argument parsing: for ``--help`` (status 0) or an invalid command line (status 2).
    """
    try:
        return _main(argv)
    except KeyboardInterrupt:  # Ctrl-C outside the runs (bench and sweep handle it around them): no traceback
        print("safetyfilter: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader left (``safetyfilter list | head -1``): no traceback, and none at exit
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


def _main(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    if args.version:
        from .. import __version__

        print(__version__)
        return 0
    if args.command == "bench":
        return _bench(args)
    if args.command == "sweep":
        from .sweep_command import main as sweep_main

        return sweep_main(args)
    if args.command == "list":
        return _list()
    if args.command == "run":
        return _run(args)
    _parser().print_help()
    return 0


if __name__ == "__main__":
    sys.exit(main())
