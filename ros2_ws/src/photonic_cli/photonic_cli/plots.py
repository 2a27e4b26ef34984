"""
``photonic plot``: the paper's figures as PNG, from a recorded bag or a ``photonic mvm`` report.

From a bag (its ``/mesh/<id>/state`` SectionStates, any graph):

* ``lock.png``, as Fig. 6a-b: each section's measured PR against its target
  over the samples, and the error ``|PR - PR*|`` on a log scale with the
  lock tolerance while its loop is closed (at most 8 sections are drawn);
* ``lock_by_column.png`` for meshes: the largest error of each mesh column
  over the samples, so the lock's progress column by column shows.

From a report (``photonic mvm --report``; the products are service answers,
not topics, so a bag does not hold them):

* ``mvm.png``, as Fig. 8a-b: each output's measured power ratio and relative
  phase against the expected ``U x``, and the errors;
* ``mvm_complex.png``, as Fig. 8c: the expected and the measured output
  fields in the complex plane (``output_fields``).

The figure functions take plain arrays, so they are tested without ROS.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import json
from pathlib import Path
from typing import Any

import numpy as np

from .session import cli_command, ToolError
from .status import state_topic_section, place, STATE_TYPE

TOLERANCE = 1e-3  # the loops' default lock tolerance, drawn for reference
MAX_SECTIONS_DRAWN = 8


@dataclass
class SectionTrace:
    """One section's states over a bag: sample, measured and target PR, error, loop closed."""

    sample: np.ndarray
    measured: np.ndarray
    target: np.ndarray
    error: np.ndarray
    active: np.ndarray

    def closed_loop_error(self) -> np.ndarray:
        """Return |error| where the loop is closed, NaN where it holds (no target to meet)."""
        return np.where(self.active, np.maximum(np.abs(self.error), 1e-12), np.nan)


def read_traces(path: Path) -> dict[str, SectionTrace]:
    """Return every section's trace in the bag at ``path`` (needs the built interfaces)."""
    from rclpy.serialization import deserialize_message
    from .bag_reader import BadBag, iter_messages, open_bag
    from .messages import get_interface
    try:
        info = open_bag(path)
        topics = [t.name for t in info.topics
                  if t.type_name == STATE_TYPE and state_topic_section(t.name)]
        if not topics:
            raise ToolError(f'{path} holds no section states (/mesh/<id>/state, '
                            f'{STATE_TYPE}): nothing to plot')
        cls = get_interface(STATE_TYPE)
        rows: dict[str, list[tuple[int, float, float, float, bool]]] = {}
        for topic, _, data in iter_messages(info, topics):
            msg = deserialize_message(data, cls)
            rows.setdefault(msg.section_id, []).append(
                (int(msg.sample), msg.measured_pr, msg.target_pr, msg.error, msg.active))
    except BadBag as error:
        raise ToolError(str(error)) from None
    traces = {}
    for section_id, values in rows.items():
        array = np.array(sorted(values))
        traces[section_id] = SectionTrace(array[:, 0].astype(int), array[:, 1], array[:, 2],
                                          array[:, 3], array[:, 4].astype(bool))
    return traces


def _pyplot() -> Any:
    """Return pyplot on the Agg backend (files only: no display is needed)."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot
    return pyplot


def lock_figure(traces: dict[str, SectionTrace], title: str) -> Any:
    """Return Fig. 6a-b: PR against target (top) and |error| on a log scale (bottom)."""
    plt = _pyplot()
    figure, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    drawn = sorted(traces)[:MAX_SECTIONS_DRAWN]
    for section_id in drawn:
        trace = traces[section_id]
        line, = top.plot(trace.sample, trace.measured, lw=1, label=section_id)
        top.plot(trace.sample, trace.target, lw=1, ls='--', color=line.get_color())
        bottom.semilogy(trace.sample, trace.closed_loop_error(), lw=1,
                        color=line.get_color())
    bottom.axhline(TOLERANCE, color='k', lw=0.8, ls=':', label='tolerance 1e-3')
    top.set_ylabel('power ratio (solid: measured, dashed: target)')
    bottom.set_ylabel('|PR - PR*| (loop closed)')
    bottom.set_xlabel('sample')
    shown = '' if len(drawn) == len(traces) else f' ({len(drawn)} of {len(traces)} sections)'
    top.set_title(f'{title}: lock of each section{shown}')
    top.legend(fontsize=7, loc='best')
    bottom.legend(fontsize=7, loc='upper right')
    figure.tight_layout()
    return figure


def column_figure(traces: dict[str, SectionTrace], title: str) -> Any | None:
    """Return the largest |error| of each mesh column over the samples (None: no mesh)."""
    columns: dict[str, list[SectionTrace]] = {}
    for section_id, trace in traces.items():
        where = place(section_id)
        if where.order[0] == 1:     # a mesh column, c<k>
            columns.setdefault(where.column, []).append(trace)
    if len(columns) < 2:
        return None
    plt = _pyplot()
    figure, axes = plt.subplots(figsize=(8, 4.5))
    colours = plt.get_cmap('viridis')(np.linspace(0, 1, len(columns)))
    for colour, column in zip(colours, sorted(columns, key=lambda c: int(c[1:]))):
        samples = np.unique(np.concatenate([t.sample for t in columns[column]]))
        worst = np.full(samples.size, np.nan)
        for trace in columns[column]:
            at = np.searchsorted(samples, trace.sample)
            np.fmax.at(worst, at, trace.closed_loop_error())
        axes.semilogy(samples, worst, lw=1, color=colour, label=column)
    axes.axhline(TOLERANCE, color='k', lw=0.8, ls=':')
    axes.set_xlabel('sample')
    axes.set_ylabel('largest |PR - PR*| of the column (loops closed)')
    axes.set_title(f'{title}: lock progress by mesh column')
    axes.legend(fontsize=7, ncol=2, loc='upper right')
    figure.tight_layout()
    return figure


def mvm_arrays(report: dict[str, Any]) -> dict[str, np.ndarray]:
    """Return the products of a ``photonic mvm`` report as arrays (products x outputs)."""
    products = report.get('products')
    if not products:
        raise ToolError('the report has no products: make it with photonic mvm --report')
    keys = ('expected_power_ratios', 'measured_power_ratios', 'expected_relative_phases',
            'measured_relative_phases', 'power_errors', 'phase_errors')
    try:
        return {key: np.array([p[key] for p in products], dtype=float) for key in keys}
    except (KeyError, TypeError, ValueError) as error:
        raise ToolError(f"the report's products are not photonic mvm's: {error}") from None


def mvm_figure(arrays: dict[str, np.ndarray], title: str) -> Any:
    """Return Fig. 8a-b: measured against expected power ratio and phase, and the errors."""
    plt = _pyplot()
    figure, axes = plt.subplots(2, 2, figsize=(9, 7))
    for column, (kind, unit) in enumerate((('power_ratios', ''), ('relative_phases', ' (rad)'))):
        expected = arrays[f'expected_{kind}']
        measured = arrays[f'measured_{kind}']
        ax = axes[0, column]
        for output in range(expected.shape[1]):
            label = (f'output {output}' if kind == 'power_ratios'
                     else f'chi {output}: outputs {output}, {output + 1}')
            ax.plot(expected[:, output], measured[:, output], 'o', ms=4, label=label)
        low, high = float(np.min(expected)), float(np.max(expected))
        ax.plot([low, high], [low, high], 'k:', lw=0.8)
        name = 'power ratio' if kind == 'power_ratios' else 'relative phase'
        ax.set_xlabel(f'expected {name}{unit}')
        ax.set_ylabel(f'measured {name}{unit}')
        ax.legend(fontsize=7)
    errors = (arrays['power_errors'].ravel(), 1e3 * arrays['phase_errors'].ravel())
    for column, (values, label) in enumerate(zip(errors, ('power ratio error',
                                                          'phase error (mrad)'))):
        ax = axes[1, column]
        ax.hist(values, bins=max(5, min(30, values.size // 2)), color='tab:gray')
        ax.set_xlabel(label)
        ax.set_ylabel('outputs')
    axes[0, 0].set_title(f'{title}: {len(arrays["power_errors"])} products')
    figure.tight_layout()
    return figure


def output_fields(power_ratios: np.ndarray, relative_phases: np.ndarray) -> np.ndarray:
    """Return ``sqrt(PR) e^{i arg y}`` per output, ``arg y_0 = 0``.

    The relative phases are those of adjacent outputs, ``chi_m = arg y_m -
    arg y_(m+1)`` (MatrixVectorProduct.srv), so ``arg y_(m+1)`` is ``-sum chi``
    up to ``m``.
    """
    phases = np.concatenate([np.zeros((power_ratios.shape[0], 1)),
                             -np.cumsum(relative_phases, axis=1)], axis=1)
    return np.sqrt(np.clip(power_ratios, 0, None)) * np.exp(1j * phases)


def complex_figure(arrays: dict[str, np.ndarray], title: str) -> Any:
    """Return Fig. 8c: expected and measured output fields ``sqrt(PR) e^{i chi}``."""
    plt = _pyplot()
    expected = output_fields(arrays['expected_power_ratios'], arrays['expected_relative_phases'])
    measured = output_fields(arrays['measured_power_ratios'], arrays['measured_relative_phases'])
    figure, ax = plt.subplots(figsize=(6, 6))
    ax.plot(expected.real.ravel(), expected.imag.ravel(), 'o', mfc='none', ms=9,
            label='expected U x')
    ax.plot(measured.real.ravel(), measured.imag.ravel(), '.', ms=6, label='measured')
    circle = np.exp(1j * np.linspace(0, 2 * np.pi, 200))
    ax.plot(circle.real, circle.imag, 'k:', lw=0.6)
    ax.set_aspect('equal')
    ax.set_xlabel('Re (phases relative to output 0)')
    ax.set_ylabel('Im')
    ax.set_title(f'{title}: outputs in the complex plane')
    ax.legend(fontsize=8)
    figure.tight_layout()
    return figure


def _save(figure: Any, path: Path) -> Path:
    figure.savefig(path, dpi=110)
    _pyplot().close(figure)
    return path


def write_figures(source: Path, out: Path) -> list[Path]:
    """Write the figures ``source`` (a bag, or a photonic mvm report) allows; their paths."""
    out.mkdir(parents=True, exist_ok=True)
    title = source.stem if source.suffix == '.json' else source.name
    if source.suffix == '.json':
        try:
            report = json.loads(source.read_text())
        except (OSError, ValueError) as error:
            raise ToolError(f'cannot read the report {source}: {error}') from None
        arrays = mvm_arrays(report if isinstance(report, dict) else {})
        return [_save(mvm_figure(arrays, title), out / 'mvm.png'),
                _save(complex_figure(arrays, title), out / 'mvm_complex.png')]
    traces = read_traces(source)
    written = [_save(lock_figure(traces, title), out / 'lock.png')]
    columns = column_figure(traces, title)
    if columns is not None:
        written.append(_save(columns, out / 'lock_by_column.png'))
    return written


@cli_command
def plot(args: argparse.Namespace) -> int:
    """``photonic plot SOURCE [--out DIR]``: write the figures and name them."""
    source = Path(args.source)
    if not source.exists():
        raise ToolError(f'{source} does not exist: give a bag (folder or .mcap) or a '
                        'photonic mvm report (.json)', 2)
    out = Path(args.out) if args.out else (source.parent if source.is_file() else source)
    for path in write_figures(source, out):
        print(path)
    return 0


def add_plot_command(commands: Any) -> None:
    """Register ``plot`` on the subparsers."""
    parser = commands.add_parser(
        'plot', help="the paper's figures as PNG from a bag or a photonic mvm report")
    parser.add_argument('source', help='a bag (folder or .mcap): lock figures; a photonic mvm '
                                       'report (.json): the products')
    parser.add_argument('--out', help='folder for the PNGs (default: the bag folder, or the '
                                      "report's folder)")
    parser.set_defaults(run=plot, verb='')
