"""One report of a whole benchmark run: ``REPORT.md`` and its PNG figures.

It reads only the JSON reports of one run's folder (``run_all.py`` gives
each run a fresh one), so every figure in it was measured in that run. A
benchmark that failed or did not run leaves its section saying so.
Run: ``python benchmarks/summary.py RUN_DIR [--out DIR]`` (``run_all.py``
calls it at the end).
"""

from __future__ import annotations

import argparse
import json
import statistics
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import matplotlib
matplotlib.use('Agg')
from matplotlib import pyplot  # noqa: E402
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter  # noqa: E402

HERE = Path(__file__).resolve().parent
FIGURES = 'figures'
MESH_SIZE = 'N (an N x N mesh has N (N - 1) PR sections)'


class Missing(Exception):
    """A section's report is not in the run (its benchmark failed or did not run)."""


@dataclass
class Run:
    """One run's folder of JSON reports, and where the summary's figures go."""

    folder: Path
    out: Path

    def load(self, name: str) -> dict[str, Any]:
        """Return ``<name>.json`` of this run, or raise ``Missing``."""
        path = self.folder / f'{name}.json'
        if not path.exists():
            raise Missing(name)
        report: dict[str, Any] = json.loads(path.read_text())
        return report

    def figure(self, name: str, figure: Any) -> str:
        """Save ``figure`` as ``figures/<name>.png`` beside the report; return its markdown."""
        folder = self.out / FIGURES
        folder.mkdir(parents=True, exist_ok=True)
        figure.tight_layout()
        figure.savefig(folder / f'{name}.png', dpi=110)
        pyplot.close(figure)
        return f'![{name}]({FIGURES}/{name}.png)'


def table(columns: Sequence[Any], rows: Sequence[Sequence[Any]]) -> list[str]:
    """Return a markdown table."""
    lines = ['| ' + ' | '.join(str(c) for c in columns) + ' |', '|' + ' --- |' * len(columns)]
    return lines + ['| ' + ' | '.join(str(c) for c in row) + ' |' for row in rows]


def as_table(report: dict[str, Any]) -> list[str]:
    """Return a benchmark's own table and its notes."""
    lines = table(report['columns'], report['rows'])
    notes = [f'- {note}' for note in report.get('notes', [])]
    return lines + ([''] + notes if notes else [])


def _log_axes(axis: Any, ticks: Sequence[float], **labels: str) -> None:
    """Log axes, the x ticks at ``ticks`` written plainly, and no minor tick labels."""
    axis.set(xscale='log', yscale='log', **labels)
    axis.set_xticks(sorted(set(ticks)), [f'{t:g}' for t in sorted(set(ticks))])
    axis.xaxis.set_minor_formatter(NullFormatter())
    axis.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    axis.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f'{value:g}'))
    axis.yaxis.set_minor_formatter(NullFormatter())


def _median(values: Sequence[float]) -> float:
    return float(statistics.median(values)) if values else float('nan')


# --- sections --------------------------------------------------------------------------

def lock_speed(run: Run) -> list[str]:
    """Show ticks to lock and fidelity: both laws, every size, ideal and paper profiles."""
    lines: list[str] = []
    figure, axes = pyplot.subplots(1, 2, figsize=(10, 4), sharey=True)
    for axis, profile in zip(axes, ('ideal', 'paper')):
        report = run.load(f'lock_speed_{profile}')
        lines += [f'**{profile} profile**: {report["title"]}', ''] + as_table(report) + ['']
        runs = report['data']['runs']
        for colour, law in enumerate(sorted({r['law'] for r in runs})):
            sizes = sorted({r['n_modes'] for r in runs if r['law'] == law})
            locked = [[r['ticks_to_lock'] for r in runs if r['law'] == law
                       and r['n_modes'] == n and r['ticks_to_lock'] is not None] for n in sizes]
            axis.plot(sizes, [_median(t) for t in locked], 'o-', color=f'C{colour}',
                      label=f'{law}, median')
            axis.plot(sizes, [max(t, default=float('nan')) for t in locked], 'x:',
                      color=f'C{colour}', label=f'{law}, worst')
        _log_axes(axis, [r['n_modes'] for r in runs], xlabel=MESH_SIZE,
                  title=f'{profile} profile')
        axis.legend()
    axes[0].set_ylabel('ticks (samples) to lock')
    return lines + [run.figure('lock_speed', figure)]


def accuracy(run: Run) -> list[str]:
    """Show the single loop's accuracy and precision and the 2x2 MVM's bits against the paper."""
    summary = run.load('paper_summary')
    lines = as_table(summary)
    try:
        budget = run.load('paper_mesh_8x8')
    except Missing:
        return lines
    return lines + ['', f'**What limits them**: {budget["title"]}', ''] + as_table(budget)


def baselines(run: Run) -> list[str]:
    """Show the closed loop against the look-up table and the global optimiser, after drift."""
    reports = [run.load('baselines')]
    try:
        reports.append(run.load('baselines_16'))
    except Missing:
        pass
    runs = [r for report in reports for r in report['data']['runs']]
    methods = list(dict.fromkeys(r['method'] for r in runs))
    cases = sorted({(r['n_modes'], r['crosstalk']) for r in runs})
    stages = (('fidelity_programmed', 'programmed'), ('fidelity_drifted', 'after the drift'),
              ('fidelity_reprogrammed', 'after re-programming'))
    columns = min(3, len(cases))
    rows = -(-len(cases) // columns)
    figure, axes = pyplot.subplots(rows, columns, squeeze=False, sharey=True,
                                   figsize=(4 * columns, 3.2 * rows))
    width = 0.8 / len(stages)
    for axis, (n, crosstalk) in zip(axes.flat, cases):
        for k, (key, label) in enumerate(stages):
            worst = [max((1 - r[key] for r in runs if r['method'] == m and r['n_modes'] == n
                          and r['crosstalk'] == crosstalk), default=float('nan'))
                     for m in methods]
            axis.bar([i + (k - 1) * width for i in range(len(methods))], worst, width,
                     label=label)
        axis.set(yscale='log', title=f'N = {n}, crosstalk {crosstalk:g}')
        axis.set_xticks(range(len(methods)), [textwrap.fill(m, 12) for m in methods],
                        fontsize=7)
        axis.axhline(1e-3, color='grey', linewidth=0.8, linestyle='--')
    for axis in axes.flat[len(cases):]:
        axis.set_visible(False)
    for row in axes:
        row[0].set_ylabel('worst infidelity')
    axes.flat[0].legend(fontsize=7)
    lines: list[str] = []
    for report in reports:
        lines += [f'**{report["title"]}**', ''] + as_table(report) + ['']
    return lines + [run.figure('baselines', figure)]


def graph_speed(run: Run) -> list[str]:
    """Show the graph's lockstep rate beside the rclpy floors and the vectorised core loop."""
    report = run.load('graph_lockstep')
    floor = run.load('closed_loop_floor')
    core = floor['data']
    data = report['data']
    figure, axis = pyplot.subplots(figsize=(6, 4))
    sizes = [d['n'] for d in data]
    axis.plot(sizes, [d['hosted']['ticks_per_s'] for d in data], 'o-', label='graph, hosted')
    separate = [d for d in data if d['processes']]
    if separate:
        axis.plot([d['n'] for d in separate],
                  [d['processes']['ticks_per_s'] for d in separate], 's',
                  label='graph, one process per section')
    axis.plot(sizes, [d['graph_pattern_floor'] for d in data], 'v--',
              label="rclpy floor, the graph's topics")
    axis.plot(sizes, [d['shared_floor'] for d in data], '^--',
              label='rclpy floor, one shared topic')
    axis.plot([c['n'] for c in core], [c['ticks_per_s'] for c in core], 'k.:',
              label='vectorised core loop (no middleware)')
    _log_axes(axis, sizes + [c['n'] for c in core], xlabel=MESH_SIZE,
              ylabel='lockstep ticks/s')
    axis.legend(fontsize=8)
    return as_table(report) + ['', f'**{floor["title"]}**, the compute floor:', ''] + \
        as_table(floor) + ['', run.figure('graph_speed', figure)]


def cost(run: Run) -> list[str]:
    """Show what a section costs against how many there are: time per tick, samples."""
    core = {c['n']: c for c in run.load('closed_loop_floor')['data']}
    graph = {d['n']: d for d in run.load('graph_lockstep')['data']}
    paper = [r for r in run.load('lock_speed_paper')['data']['runs'] if r['law'] == 'sine']
    # Median chip samples per N (bring-up, lock) over the paper seeds, for the table and plot.
    samples = {key: {n: _median([r[key] for r in paper if r['n_modes'] == n
                                 and r.get(key) is not None])
                     for n in {r['n_modes'] for r in paper}}
               for key in ('characterisation_ticks', 'ticks_to_lock')}
    rows = []
    for n in sorted(set(core) | set(graph) | {r['n_modes'] for r in paper}):
        bring_up = samples['characterisation_ticks'].get(n, float('nan'))
        lock = samples['ticks_to_lock'].get(n, float('nan'))
        c, g = core.get(n), graph.get(n)
        rows.append([
            n, n * (n - 1),
            f'{1e6 / c["ticks_per_s"] / c["sections"]:.1f}' if c else '-',
            f'{g["hosted"]["cpu_us_per_section_tick"]:.0f}' if g else '-',
            f'{g["hosted"]["rss_mb_per_section"]:.1f}' if g else '-',
            f'{bring_up:.0f}' if bring_up == bring_up else '-',
            f'{lock:.0f}' if lock == lock else '-'])
    figure, (left, right) = pyplot.subplots(1, 2, figsize=(10, 4))
    left.plot(list(core), [1e6 / c['ticks_per_s'] for c in core.values()], 'k.-',
              label='vectorised core')
    left.plot(list(graph), [1e6 / d['hosted']['ticks_per_s'] for d in graph.values()], 'o-',
              label='graph, hosted (wall)')
    _log_axes(left, list(core) + list(graph), xlabel=MESH_SIZE, ylabel='us per tick')
    left.legend(fontsize=8)
    sizes = sorted({r['n_modes'] for r in paper})
    for key, label in (('characterisation_ticks', 'bring-up'), ('ticks_to_lock', 'lock')):
        right.plot(sizes, [samples[key][n] for n in sizes], 'o-', label=label)
    _log_axes(right, sizes, xlabel=MESH_SIZE, ylabel='chip samples (median)',
              title='paper profile, sine law')
    right.legend(fontsize=8)
    return table(['N', 'PR sections', 'core us / section tick', 'graph CPU us / section tick',
                  'graph MB / section', 'bring-up samples (paper)',
                  'samples to lock (paper, sine)'], rows) + [
        '', '- core: the vectorised closed loop (`closed_loop_floor.py`); graph: the whole '
        '`photonic up` process tree, hosted (`graph_lockstep.py`); samples: medians over '
        'the paper lock-speed seeds.', '', run.figure('cost', figure)]


SECTIONS: tuple[tuple[str, Callable[[Run], list[str]]], ...] = (
    ('Lock speed', lock_speed),
    ('Accuracy against the paper', accuracy),
    ('Against a look-up table and a global optimiser', baselines),
    ("The graph's speed against the rclpy floors", graph_speed),
    ('Cost against the number of sections', cost),
)


def write_summary(folder: Path, out: Path, header: Sequence[str] = ()) -> tuple[Path, list[str]]:
    """Write ``out/REPORT.md`` and ``out/figures/*.png``; return it and what was not measured."""
    run = Run(folder, out)
    lines = ['# Benchmark report', '', *header]
    missing = []
    for title, section in SECTIONS:
        lines += ['', f'## {title}', '']
        try:
            lines += section(run)
        except Missing as absent:
            missing.append(title)
            lines.append(f'**Not measured in this run**: `{absent}.json` is missing (its '
                         "benchmark failed or did not run; see the run's logs).")
    out.mkdir(parents=True, exist_ok=True)
    path = out / 'REPORT.md'
    path.write_text('\n'.join(lines) + '\n')
    return path, missing


def main() -> int:
    """Summarise a run folder; exit 1 if a section could not be measured."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('folder', type=Path, help="a run's folder of JSON reports")
    parser.add_argument('--out', type=Path, default=HERE, help='where REPORT.md goes')
    args = parser.parse_args()
    path, missing = write_summary(args.folder, args.out)
    print(f'wrote {path}' + (f'; not measured: {", ".join(missing)}' if missing else ''))
    return 1 if missing else 0


if __name__ == '__main__':
    raise SystemExit(main())
