"""``safetyfilter sweep``: its arguments and what it does (the library part is :mod:`safetyfilter.harness.sweep`)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

EPILOG = """\
examples:
  safetyfilter sweep --scenario paper-exp --param n=2,5,10 --param g=0.2,0.5 --episodes 5 --duration 1
  safetyfilter sweep --scenario paper-exp --param n=2,5,10 --param g=0.2,0.5 --episodes 10 --duration 1 --resume
  safetyfilter sweep --scenario paper-exp --param max_force=40,80 --scheduler tcp://10.0.0.5:8786
  safetyfilter sweep --store sweep.sqlite --export runs.csv        # export only

Every finished run is committed to the store at once (one row per run, keyed by its parameters and seed; its
engine column says which engine ran it, --engine is not part of the key).
An existing store is only added to with --resume (the runs it holds are not run again; failed ones only with
--retry-failed). Ctrl-C stops the workers, prints what finished and exits with status 130."""


def add_parser(sub) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to the CLI's subparsers ``sub``."""
    p = sub.add_parser("sweep", help="a parameter sweep on Dask, each run stored at once (resumable)",
                       formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG)
    p.add_argument("--scenario", action="append", help="a scenario to sweep (repeatable; required to run)")
    p.add_argument("--law", action="append", help="a law (repeatable; default: reduced)")
    p.add_argument("--backend", action="append", help="a backend (repeatable; default: analytic)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="a law, backend or scenario parameter and its values (repeatable; law.NAME, backend.NAME, "
                        "scenario.NAME when two take NAME)")
    from .cli import _engine_flag

    _engine_flag(p)
    p.add_argument("--episodes", type=int, default=1,
                   help="seeds per configuration of a scenario with random parts: --seed, --seed + 1, ... "
                        "(default: 1)")
    p.add_argument("--seed", type=int, default=0, help="the first seed (default: 0)")
    p.add_argument("--duration", type=float, help="simulated seconds per run (default: each scenario's)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="worker processes of the local Dask cluster (1: in this process; default: the cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this existing Dask cluster instead")
    p.add_argument("--store", metavar="PATH", help="the SQLite results store (default: sweep.sqlite in --out or "
                                                   "the current directory)")
    p.add_argument("--resume", action="store_true", help="add to an existing store: run only the missing runs")
    p.add_argument("--retry-failed", action="store_true", help="with --resume: also run again the failed runs")
    p.add_argument("--out", metavar="DIR", help="also write the store's table as <name>.csv and <name>.json into DIR")
    p.add_argument("--name", default="sweep", help="file name stem for --out (default: sweep)")
    p.add_argument("--export", action="append", default=[], metavar="FILE",
                   help="write the store's table to FILE (.csv or .json; repeatable); without --scenario: "
                        "export only")
    p.add_argument("--format", default="table", help="the table on stdout: table, markdown, csv or json "
                                                     "(default: table)")
    return p


def _fail(message: str) -> int:
    print(f"safetyfilter: {message}", file=sys.stderr)
    return 2


def main(args) -> int:
    """Run ``safetyfilter sweep`` with parsed ``args``; the exit status: 0 when every run of the grid is stored
    ``ok``, 1 when one failed or was lost (or the cluster lost every worker), 2 on bad arguments, 130 on
    Ctrl-C."""
    from ..backends.registry import backend as make_backend
    from ..errors import StoreError
    from ..laws import LAW_NAMES
    from . import preflight, report, scenarios
    from .store import ResultStore
    from .sweep import expand, progress_bar, resolve_params, run_sweep, summary_columns, table_rows, validate

    # everything the sweep needs is checked before the first run
    try:
        if args.format not in report.FORMATS:
            raise ValueError(f"unknown format {args.format!r}; choose one of {', '.join(report.FORMATS)}")
        from .cli import check_engine

        check_engine(args.engine)
        preflight.duration(args.duration)
        preflight.seed(args.seed)
        preflight.positive_int(args.episodes, "--episodes")
        preflight.positive_int(args.jobs, "--jobs")
        preflight.name(args.name)
        if args.retry_failed and not args.resume:
            raise ValueError("--retry-failed needs --resume (it reruns failed runs of an existing store)")
        out = preflight.writable_dir(args.out, "--out") if args.out else None
        store_path = Path(args.store) if args.store else (out or Path.cwd()) / "sweep.sqlite"
        for path in args.export:
            if Path(path).suffix.lower() not in (".csv", ".json"):
                raise ValueError(f"--export {path}: the file must end in .csv or .json")
            preflight.writable_file(path, "--export", parents=True)
        if not args.scenario:
            if not args.export:
                raise ValueError("give --scenario to run a sweep, or --export FILE to export a store")
            if args.param or args.law or args.backend or args.resume or args.engine != "auto":
                raise ValueError("--param, --law, --backend, --engine and --resume need --scenario")
            if not store_path.is_file():
                raise ValueError(f"--store {store_path}: no results store there to export")
            with ResultStore(store_path, readonly=True) as store:
                rows = store.rows()
            return _export(rows, args.export)
        known = scenarios.names()
        for s in args.scenario:
            if s not in known:
                raise ValueError(f"unknown scenario {s!r}; choose one of {', '.join(known)}")
            ok, why = scenarios.available(s)
            if not ok:
                raise ValueError(why)
        laws = list(dict.fromkeys(args.law or ["reduced"]))
        for law in laws:
            if law not in LAW_NAMES:
                raise ValueError(f"unknown law {law!r}; choose one of {', '.join(LAW_NAMES)}")
        backends = list(dict.fromkeys(args.backend or ["analytic"]))
        for b in backends:
            try:
                make_backend(b)
            except (ValueError, TypeError, ImportError) as exc:
                raise ValueError(f"backend {b!r}: {exc}") from exc
        from .sweep import parse_param

        specs = [parse_param(t) for t in args.param]
        if args.duration is not None:
            if any(n.rpartition(".")[2] == "duration" for n, _ in specs):
                raise ValueError("--duration and --param duration=... both set the duration: give one")
            specs.append(("scenario.duration", (args.duration,)))
        scen = list(dict.fromkeys(args.scenario))
        params = resolve_params(specs, scen, laws, backends)
        runs = expand(scen, laws, backends, params, args.seed, args.episodes, args.engine)
        validate(runs)
        if store_path.is_dir():
            raise ValueError(f"--store {store_path}: is a directory, give a file name")
        if not store_path.exists():  # an existing one is checked by opening it
            preflight.writable_dir(store_path.parent, "--store")
        from .executor import Executor, NoWorkersError

        executor = Executor(args.jobs, args.scheduler)  # checks the address (connects only when entered)
        # a damaged store, another file, another grid without --resume: refused, the file untouched
        store = ResultStore(store_path)
        try:
            store.claim([r.key for r in runs], resume=args.resume)  # atomic: one sweep claims a fresh store
        except StoreError:
            store.close()  # never removed here: the sweep that claimed it may be writing it
            raise
    except (ValueError, TypeError, ImportError) as exc:
        return _fail(str(exc))

    unseeded = [s for s in scen if not _takes_seed(s)]
    if unseeded and args.episodes > 1:
        print(f"safetyfilter sweep: {', '.join(unseeded)} has no random parts: one run per configuration, not "
              f"{args.episodes}", file=sys.stderr)
    status = 0
    with store:
        from .sweep import pending

        todo = len(pending(runs, store, args.retry_failed))
        if not todo:  # a complete store: no cluster to start
            executor = Executor(1)
        bar, update = progress_bar(todo)  # the runs this sweep does (not those the store holds)
        summary = None
        try:
            with executor:
                print(f"safetyfilter sweep: {start_line(len(runs), todo, executor.describe())}, store {store_path}",
                      file=sys.stderr)
                if bar is not None:
                    with bar:
                        summary = run_sweep(runs, store, executor, args.retry_failed, update)
                else:
                    summary = run_sweep(runs, store, executor, args.retry_failed)
        except KeyboardInterrupt:  # during the cluster's start or stop
            summary = summary or _interrupted(runs, store)
            summary.interrupted = True
        except (OSError, NoWorkersError, StoreError) as exc:
            try:
                stored = len(store)
            except StoreError:
                stored = None
            if stored == 0 and _discard(store):
                print(f"safetyfilter: {exc}; no run was stored: {store_path}, which this sweep created, is "
                      "removed", file=sys.stderr)
            elif isinstance(exc, StoreError):
                print(f"safetyfilter: {exc} ({stored} runs stored; --resume runs the rest)", file=sys.stderr)
            else:
                print(f"safetyfilter: {exc}; the finished runs are in {store_path} ({stored} runs; --resume runs "
                      "the rest)", file=sys.stderr)
            return 1
        rows = table_rows(store, runs)
        if rows:
            pcols = list(dict.fromkeys(k for r in rows for k in r if "." in k))
            cols = ["scenario", "law", "backend", "engine", *pcols, "seed", "status", *summary_columns(rows), "error"]
            from .bench import schema

            title = "one row per run of this sweep's grid (scenario x law x backend x parameters x seed)"
            print(report.render(rows, {title: cols}, args.format, header={"store": str(store_path),
                                                                        "runs": summary.line()},
                                title="safetyfilter sweep", schema=schema()), end="")
        other = [r for r in rows if r["status"] == "ok" and args.engine != "auto" and r.get("engine") != args.engine]
        if other:  # a resumed store: runs an earlier sweep stored with another engine are not run again
            print(f"safetyfilter sweep: {len(other)} of the stored runs in the table did not run on --engine "
                  f"{args.engine} (an earlier sweep stored them; their engine column says which ran, empty: not "
                  "recorded)", file=sys.stderr)
        files = ([out / f"{args.name}.csv", out / f"{args.name}.json"] if out is not None else []) + args.export
        if files and _export(store.rows(), files):
            print(f"safetyfilter sweep: {summary.line()}; the runs are kept in {store_path}", file=sys.stderr)
            return 1
        print(f"safetyfilter sweep: {summary.line()}", file=sys.stderr)
        if summary.interrupted:
            return 130
        if any(r["status"] != "ok" for r in rows):  # a failed or lost run of this grid: said, and the status says so
            status = 1
    return status


def _export(rows, files) -> int:
    """Write ``rows`` to each file (each whole or not at all); 0, or 1 after saying which could not be written."""
    from .store import export

    paths = []
    for path in files:
        try:
            paths.append(export(rows, path))
        except OSError as exc:
            if paths:
                print("wrote " + ", ".join(str(p) for p in paths), file=sys.stderr)
            print(f"safetyfilter: cannot write {path} ({exc.strerror or exc}); nothing of it is left (a file there "
                  "before is unchanged)", file=sys.stderr)
            return 1
    if paths:
        print("wrote " + ", ".join(str(p) for p in paths), file=sys.stderr)
    return 0


def _discard(store) -> bool:
    """Close ``store``; remove it when this sweep created it and it holds no run (no empty store left behind).
    Whether it was removed."""
    remove = store.created and not store.readonly and len(store) == 0
    store.close()
    if remove:
        for part in ("", "-wal", "-shm", "-journal"):
            Path(f"{store.path}{part}").unlink(missing_ok=True)
    return remove


def start_line(total: int, todo: int, where: str) -> str:
    """What a sweep says when it starts: the runs it will run, on what; a resumed one also how many the store
    already holds (``"27 of 60 runs on ..., 33 already in the store"``), so the count is the work ahead."""
    if todo == total:
        return f"{total} runs on {where}"
    if todo == 0:
        return f"0 of {total} runs to run (all {total} already in the store)"
    return f"{todo} of {total} runs on {where}, {total - todo} already in the store"


def _takes_seed(scenario: str) -> bool:
    from .sweep import takes_seed

    return takes_seed(scenario)


def _interrupted(runs, store):
    from .sweep import Summary, pending

    left = pending(runs, store)
    return Summary(total=len(runs), skipped=len(runs) - len(left), interrupted=True)
