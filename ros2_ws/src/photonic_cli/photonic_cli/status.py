"""
``photonic status``: every section of a running graph, laid out like the mesh.

The sections are the graph's ``/mesh/<id>/state`` topics (SectionState), so
the view needs no config. It reads them best effort with a queue of one: a
viewer sees the newest state and never holds a controller's writer back.
The chip's line comes from its ``/diagnostics`` status, the first published
after the viewer starts (a graph without a chip has none). ``--once`` prints
one line per section, its id first, for scripts; the live view (rich)
redraws a grid of columns by rows, coloured by state, with the sections
that are not locked listed below it, worst first.

The rendering functions take any objects with SectionState's fields, so
they are tested without ROS.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import re
import time
from typing import Any, Iterable

from .session import cli_command, Session, ToolError

STATE_TYPE = 'photonic_interfaces/msg/SectionState'
_STATE_TOPIC = re.compile(r'^/mesh/(?P<id>[A-Za-z0-9_]+)/state$')
_SECTION_ID = re.compile(
    r'^(?P<kind>[a-z]+)_(?:c(?P<column>\d+)_)?r(?P<row>\d+)_(?P<knob>[a-z]+)$')
_KNOB_MARKS = {'theta': 'θ', 'phi': 'φ', 'psi': 'ψ', 'delta': 'δ'}
# A section whose newest state is older than this (wall time) is shown as silent.
STALE_S = 2.0
REFRESH_HZ = 4.0
REDISCOVER_S = 2.0   # the live view looks for new sections this often
DETAIL_ROWS = 12


@dataclass(frozen=True)
class Place:
    """Where a section sits in the grid: its column label, row and knob."""

    column: str
    order: tuple[int, int]
    row: int
    knob: str


def place(section_id: str) -> Place:
    """Return the grid place of ``mzi_c2_r1_theta``, ``gen_r0_psi`` and the like (others last)."""
    match = _SECTION_ID.match(section_id)
    if match is None:
        return Place(section_id, (3, 0), 0, section_id)
    kind, column, row = match['kind'], match['column'], int(match['row'])
    if kind == 'gen':
        return Place('gen', (0, 0), row, match['knob'])
    if column is not None:
        return Place(f'c{column}', (1, int(column)), row, match['knob'])
    return Place(kind, (2, 0), row, match['knob'])


def lock_word(state: Any) -> str:
    """Return ``locked``, ``extremum`` (out of reach, held at the nearest) or ``no``."""
    return 'locked' if state.locked else ('extremum' if state.saturated else 'no')


def condition(state: Any | None, age_s: float = 0.0) -> str:
    """Return the state's word: locked, extremum, locking, holding, silent or missing."""
    if state is None:
        return 'missing'
    if age_s > STALE_S:
        return 'silent'
    if state.lifecycle_state != 'active':
        return 'holding'
    if state.locked or state.saturated:
        return 'locked' if state.locked else 'extremum'
    return 'locking'


_STYLES = {'locked': 'green', 'extremum': 'cyan', 'locking': 'yellow', 'holding': 'magenta',
           'silent': 'red', 'missing': 'red dim'}


def snapshot_line(section_id: str, state: Any | None) -> str:
    """Return one section as ``--once`` prints it: the id, then ``key=value`` fields."""
    if state is None:
        return f'{section_id} state=missing'
    return (f'{section_id} lifecycle={state.lifecycle_state} target={state.target_pr:.6f} '
            f'measured={state.measured_pr:.6f} error={state.error:+.3e} '
            f'slope={state.slope:+d} heater_v={state.heater_voltage_v:.4f} '
            f'lock={lock_word(state)} period_ms={1e3 * state.loop_period_s:.3f} '
            f'sample={state.sample}')


def chip_line(diagnostic: Any | None, chip_publishes: bool = False,
              waited_s: float = 0.0) -> str:
    """Return the chip's one line from its DiagnosticStatus (None: not heard yet).

    Without a status it says whether the graph has the chip's /diagnostics
    publisher (``chip_publishes``) and how long the tool waited.
    """
    if diagnostic is None:
        waited = f' in {waited_s:g} s' if waited_s > 0 else ' yet'
        if chip_publishes:
            return f'chip: no /diagnostics{waited}, though the chip publishes them'
        return f'chip: no /diagnostics{waited} (the graph has no chip publishing them)'
    values = {kv.key: kv.value for kv in diagnostic.values}
    return (f'chip: {diagnostic.message} | sample {values.get("sample", "?")} | '
            f'{values.get("achieved samples/s", "?")} samples/s (rate '
            f'{values.get("sample rate (Hz)", "?")} Hz, {values.get("clock mode", "?")}) | '
            f'lockstep timeouts {values.get("lockstep timeouts", "?")}')


def sort_sections(section_ids: Iterable[str]) -> list[str]:
    """Sort section ids column by column, row by row, then by knob."""
    return sorted(section_ids, key=lambda s: (place(s).order, place(s).row, place(s).knob, s))


def grid(states: dict[str, Any], section_ids: Iterable[str], ages: dict[str, float],
         values: bool = True) -> Any:
    """Return a rich Table: a column per mesh column, a row per mesh row, coloured by state.

    Each section is its knob's mark (θ, φ, ψ, δ) followed, with ``values``,
    by its error; without, the marks alone fit a 16 x 16 mesh in 80 columns.
    """
    from rich.table import Table
    from rich.text import Text
    places = {s: place(s) for s in section_ids}
    columns = sorted({(p.order, p.column) for p in places.values()})
    rows = sorted({p.row for p in places.values()})
    table = Table(box=None, pad_edge=False, padding=(0, 1))
    table.add_column('', style='bold', no_wrap=True, min_width=3)
    for _, label in columns:
        table.add_column(label, no_wrap=True)
    for row in rows:
        cells = []
        for _, label in columns:
            here = sorted((s for s, p in places.items() if p.column == label and p.row == row),
                          key=lambda s: places[s].knob, reverse=True)
            text = Text()
            for section_id in here:
                state = states.get(section_id)
                knob = places[section_id].knob
                word = condition(state, ages.get(section_id, 0.0))
                text.append(_KNOB_MARKS.get(knob, knob[:1]), style=_STYLES[word])
                if values:
                    text.append('  ---  ' if state is None else f'{state.error:+.0e} ',
                                style=_STYLES[word])
            cells.append(text)
        table.add_row(f'r{row}', *cells)
    return table


def grid_width(section_ids: Iterable[str]) -> int:
    """Return about how many characters the grid with values needs."""
    places = [place(s) for s in section_ids]
    columns = {p.column for p in places}
    per_cell = max(sum(1 for q in places if q.column == p.column and q.row == p.row)
                   for p in places) if places else 1
    return 4 + len(columns) * (8 * per_cell + 1)


def details(states: dict[str, Any], section_ids: Iterable[str], ages: dict[str, float],
            limit: int = DETAIL_ROWS) -> Any:
    """Return a rich Table of the sections that are not locked, largest error first."""
    from rich.table import Table
    off = [s for s in section_ids
           if condition(states.get(s), ages.get(s, 0.0)) not in ('locked', 'extremum')]
    off.sort(key=lambda s: -abs(states[s].error) if s in states else -float('inf'))
    more = f' (first {limit})' if len(off) > limit else ''
    table = Table(title=f'{len(off)} not locked{more}', title_justify='left')
    for name in ('section', 'lifecycle', 'target', 'measured', 'error', 'slope', 'heater V',
                 'period ms'):
        table.add_column(name)
    for section_id in off[:limit]:
        state = states.get(section_id)
        if state is None:
            table.add_row(section_id, 'no state yet', *[''] * 6)
            continue
        table.add_row(section_id, state.lifecycle_state, f'{state.target_pr:.4f}',
                      f'{state.measured_pr:.4f}', f'{state.error:+.2e}', f'{state.slope:+d}',
                      f'{state.heater_voltage_v:.3f}', f'{1e3 * state.loop_period_s:.2f}')
    return table


def view(states: dict[str, Any], section_ids: list[str], ages: dict[str, float],
         diagnostic: Any | None, width: int = 80) -> Any:
    """Return the live view: the chip's line, the counts, the grid and what is not locked."""
    from rich.console import Group
    from rich.text import Text
    words = [condition(states.get(s), ages.get(s, 0.0)) for s in section_ids]
    counts = ', '.join(f'{words.count(w)} {w}' for w in _STYLES if words.count(w))
    parts = [Text(chip_line(diagnostic)), Text(f'{len(section_ids)} sections: {counts}'),
             grid(states, section_ids, ages, values=grid_width(section_ids) <= width)]
    if any(w not in ('locked', 'extremum') for w in words):
        parts.append(details(states, section_ids, ages))
    return Group(*parts)


class _Watcher:
    """The hidden node's subscriptions: newest state per section and the chip's status."""

    def __init__(self, session: Session, section_ids: list[str]) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from photonic_ros import names, qos
        self.states: dict[str, Any] = {}
        self.heard: dict[str, float] = {}
        self.diagnostic: Any | None = None
        self.watch(session, section_ids)
        # Volatile: only statuses published from now on (about one a second). A
        # transient-local reader is handed the writer's old ones first, and --once
        # printed one from before the sections had started.
        session.node.create_subscription(DiagnosticArray, names.DIAGNOSTICS,
                                         self._on_diagnostics, qos.TELEMETRY)

    def watch(self, session: Session, section_ids: Iterable[str]) -> None:
        """Subscribe to these sections' states."""
        from photonic_interfaces.msg import SectionState
        from photonic_ros import names, qos
        for section_id in section_ids:
            session.node.create_subscription(SectionState, names.section_state(section_id),
                                             self._on_state, qos.NEWEST)

    def _on_state(self, msg: Any) -> None:
        self.states[msg.section_id] = msg
        self.heard[msg.section_id] = time.monotonic()

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if status.name.startswith('chip'):
                self.diagnostic = status

    def ages(self) -> dict[str, float]:
        now = time.monotonic()
        return {s: now - t for s, t in self.heard.items()}


def state_topic_section(name: str) -> str | None:
    """Return the section id of a ``/mesh/<id>/state`` topic name, else None."""
    match = _STATE_TOPIC.match(name)
    return match['id'] if match else None


def _found_sections(session: Session) -> list[str]:
    return sort_sections(section for name, types in session.node.get_topic_names_and_types()
                         if STATE_TYPE in types and (section := state_topic_section(name)))


def _chip_publishes(session: Session) -> bool:
    from photonic_ros import names
    return any(info.node_name == 'chip'
               for info in session.node.get_publishers_info_by_topic(names.DIAGNOSTICS))


def _sections(session: Session, spin_time: float) -> list[str]:
    """Wait for a first section state topic, then until discovery settles (0.5 s)."""
    # Node names can be discovered before their topics: settling on the names
    # alone could end with no section at all.
    deadline = time.monotonic() + spin_time
    if not session.wait(lambda: bool(_found_sections(session)), spin_time):
        raise ToolError(f'no section states (/mesh/<id>/state) in the graph after '
                        f'{spin_time:g} s: is a graph running in this ROS_DOMAIN_ID?')
    return session.settle(lambda: _found_sections(session),
                          max(0.5, deadline - time.monotonic()))


@cli_command
def status(args: argparse.Namespace) -> int:
    """``photonic status [--once]``: the sections of the running graph."""
    if not args.timeout > 0:
        raise ToolError(f'--timeout {args.timeout:g}: give a positive number of seconds', 2)
    with Session() as session:
        section_ids = _sections(session, args.timeout)
        watcher = _Watcher(session, section_ids)
        if args.once:
            session.wait(lambda: len(watcher.states) == len(section_ids)
                         and watcher.diagnostic is not None, args.timeout)
            print(chip_line(watcher.diagnostic, _chip_publishes(session), args.timeout))
            for section_id in section_ids:
                print(snapshot_line(section_id, watcher.states.get(section_id)))
            return 0 if len(watcher.states) == len(section_ids) else 1
        from rich.console import Console
        from rich.live import Live
        console = Console()
        with Live(console=console, refresh_per_second=REFRESH_HZ, screen=False) as live:
            while True:
                for _ in range(int(REDISCOVER_S * REFRESH_HZ)):
                    live.update(view(watcher.states, section_ids, watcher.ages(),
                                     watcher.diagnostic, console.width))
                    session.wait(lambda: False, 1.0 / REFRESH_HZ)
                # Sections discovered (or started) later join the view.
                later = [s for s in _found_sections(session) if s not in section_ids]
                if later:
                    watcher.watch(session, later)
                    section_ids = sort_sections([*section_ids, *later])


def add_status_command(commands: Any) -> None:
    """Register ``status`` on the subparsers."""
    parser = commands.add_parser(
        'status', help='every section of the running graph, live or once',
        description='every section of the running graph: a live view laid out like the '
                    'mesh (Ctrl-C ends it), or --once one line per section')
    parser.add_argument('--once', action='store_true',
                        help='print the chip and one line per section, then exit (1 if a '
                             'section sent no state within --timeout)')
    parser.add_argument('--timeout', type=float, default=10.0, metavar='S',
                        help='discovery time, and with --once the wait for every state '
                             '(default: %(default)s)')
    parser.set_defaults(run=status, verb='')
