"""The long run of the fuzz matrix (tests/fuzz_matrix.py), outside pytest: every cell, every state family, and
episodes, with seeded numpy generators; prints the figures (steps, episodes, checks per invariant, statuses,
the failing cells with one reproducer each).

    python benchmarks/fuzz_matrix.py                          # the whole matrix, default sizes
    python benchmarks/fuzz_matrix.py --rows sphere-in --laws discrete --examples 50

Minutes on the 2-core machine: run it when it is idle.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from tests import fuzz_matrix as fm


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", nargs="*", default=list(fm.ROW_TYPES), choices=fm.ROW_TYPES)
    ap.add_argument("--laws", nargs="*", default=list(fm.LAWS), choices=fm.LAWS)
    ap.add_argument("--examples", type=int, default=40, help="single steps per cell and state family")
    ap.add_argument("--episodes", type=int, default=4, help="episodes from an admissible start per cell")
    ap.add_argument("--steps", type=int, default=500, help="steps per such episode")
    ap.add_argument("--recoveries", type=int, default=2, help="episodes from outside per cell (200 steps)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    tally = fm.Tally()
    t0 = time.perf_counter()
    cells = fm.cells(row_types=args.rows, laws=args.laws)
    for n, cell in enumerate(cells):
        base = args.seed * 10**6 + n * 10**4
        for f, family in enumerate(fm.FAMILIES):
            for i in range(args.examples):
                c = fm.make_cell(*cell)
                rng = np.random.default_rng(base + f * 1000 + i)
                state, u_nom = fm.draw_state(c, family, rng)
                fm.check_step(c, state, u_nom, c.filt.step(state, u_nom), tally)
        for i in range(args.episodes):
            fm.episode(fm.make_cell(*cell), np.random.default_rng(base + 8000 + i), args.steps, tally)
        for i in range(args.recoveries):
            fm.episode(fm.make_cell(*cell), np.random.default_rng(base + 9000 + i), 200, tally,
                       start=("outside", "outward")[i % 2])
    print(f"fuzz matrix: {len(cells)} cells x {len(fm.FAMILIES)} state families, {args.examples} examples each, "
          f"{args.episodes} episodes of {args.steps} steps and {args.recoveries} recoveries of 200 steps per cell "
          f"({time.perf_counter() - t0:.0f} s)")
    print(fm.summary(tally))
    return 1 if tally.failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
