"""Run the benchmarks and write one report, ``benchmarks/REPORT.md``, and its figures.

``make bench`` runs it. The core's benchmarks run ``--jobs`` at a time (one
per core), then the graph's alone, since its rates are what it measures.
Each writes its JSON into a fresh folder, ``reports/run_<time>/`` (with
every benchmark's log), and ``summary.py`` builds the report from that
folder only. The full run takes about 14 minutes on 2 cores; ``--quick``
runs each benchmark small, in a few minutes (what the tests run). The
sensitivity sweep and the calibration chooser are not in the report: run
them on their own.
Run: ``python benchmarks/run_all.py [--quick] [--out DIR] [--runs DIR] [--jobs 2]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from report import machine, REPORTS, REPORTS_ENV
from summary import table, write_summary

HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class Benchmark:
    """One benchmark of the report: its script, its arguments in full and quick runs."""

    script: str
    full: tuple[str, ...]
    # None: not in a quick run.
    quick: tuple[str, ...] | None
    # Timed against the middleware: runs alone, after the others.
    alone: bool = False


# Longest first, so two at a time finish together.
PLAN = (
    Benchmark('baselines.py', ('--sizes', '4,8', '--seeds', '0-1'),
              ('--sizes', '4', '--seeds', '0-0', '--crosstalk', '0.02')),
    Benchmark('lock_speed.py', ('--name', 'lock_speed_paper', '--profile', 'paper',
                                '--sizes', '2,4,8,16', '--seeds', '0-9'),
              ('--name', 'lock_speed_paper', '--profile', 'paper', '--sizes', '2,4',
               '--seeds', '0-1')),
    Benchmark('baselines.py', ('--name', 'baselines_16', '--sizes', '16', '--seeds', '0-1',
                               '--crosstalk', '0.02'), None),
    Benchmark('paper_figures.py', ('--jobs', '1'),
              ('--jobs', '1', '--no-budget', '--mvm-seeds', '0-1', '--sweep-step', '0.05',
               '--hold-s', '1')),
    Benchmark('lock_speed.py', ('--name', 'lock_speed_ideal', '--sizes', '2,4,8,16',
                                '--seeds', '0-19'),
              ('--name', 'lock_speed_ideal', '--sizes', '2,4,8', '--seeds', '0-2')),
    Benchmark('closed_loop_floor.py', (), ('--sizes', '2,4,8', '--ticks', '200')),
    Benchmark('graph_lockstep.py', (), ('--sizes', '4,8', '--processes', '', '--ticks', '100'),
              alone=True),
)


@dataclass(frozen=True)
class Outcome:
    """How one benchmark of the run went."""

    benchmark: Benchmark
    args: tuple[str, ...]
    code: int
    wall_s: float
    log: Path


def run_one(benchmark: Benchmark, args: tuple[str, ...], folder: Path, index: int) -> Outcome:
    """Run one benchmark with its output in ``folder``; its log is ``<index>_<script>.log``."""
    log = folder / f'{index}_{Path(benchmark.script).stem}.log'
    start = time.monotonic()
    with log.open('w') as out:
        code = subprocess.call([sys.executable, str(HERE / benchmark.script), *args],
                               cwd=HERE, stdout=out, stderr=subprocess.STDOUT,
                               env={**os.environ, REPORTS_ENV: str(folder)})
    outcome = Outcome(benchmark, args, code, time.monotonic() - start, log)
    status = 'ok' if code == 0 else f'FAILED (exit {code}; see {log})'
    print(f'== {benchmark.script} {" ".join(args)}: {outcome.wall_s:.0f} s, {status}',
          flush=True)
    return outcome


def _commit() -> str:
    try:
        head = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=HERE,
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain'], cwd=HERE, capture_output=True,
                               text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return 'unknown (not a git checkout)'
    return head + (' with uncommitted changes' if dirty else '')


def main() -> int:
    """Run the plan, then write the report; the exit code is 1 if anything failed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true',
                        help='every benchmark small: a few minutes (the tests run this)')
    parser.add_argument('--out', type=Path, default=HERE,
                        help='where REPORT.md and figures/ go (default benchmarks/)')
    parser.add_argument('--runs', type=Path, default=REPORTS,
                        help="where the run's folder of JSON reports and logs goes "
                             '(default reports/)')
    parser.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1),
                        help='core benchmarks run at once (default: 2, or 1 on one core)')
    args = parser.parse_args()
    if args.jobs < 1:
        parser.error(f'--jobs must be 1 or more, got {args.jobs}')
    folder = args.runs / time.strftime('run_%Y%m%d_%H%M%S')
    folder.mkdir(parents=True)
    start = time.monotonic()
    stamp = time.strftime('%Y-%m-%d %H:%M %Z')
    planned = [(i, b, b.full if not args.quick else b.quick) for i, b in enumerate(PLAN)
               if b.quick is not None or not args.quick]
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        together = [pool.submit(run_one, b, a, folder, i) for i, b, a in planned if not b.alone]
        outcomes = [f.result() for f in together]
    outcomes += [run_one(b, a, folder, i) for i, b, a in planned if b.alone]
    command = 'python benchmarks/run_all.py' + (' --quick' if args.quick else '')
    header = [
        f'Measured on {stamp} by `{command}` (`make bench` runs it in full), at commit '
        f'{_commit()}, on {machine()}. Every figure below comes from this run: '
        f'{time.monotonic() - start:.0f} s of wall time, core benchmarks {args.jobs} at a '
        f"time, then the graph's alone. Its JSON reports and logs were in `{folder.name}/`.",
        '', *table(['benchmark', 'arguments', 'wall s', 'status'],
                   [[o.benchmark.script, ' '.join(o.args) or '(defaults)', f'{o.wall_s:.0f}',
                     'ok' if o.code == 0 else f'FAILED (exit {o.code})'] for o in outcomes])]
    path, missing = write_summary(folder, args.out, header)
    failed = [o for o in outcomes if o.code]
    print(f'wrote {path}' + (f'; not measured: {", ".join(missing)}' if missing else ''))
    return 1 if failed or missing else 0


if __name__ == '__main__':
    sys.exit(main())
