"""Shared output of the benchmarks: a rich table on the terminal, markdown and JSON in reports/."""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path
from typing import Any, Sequence

from rich.console import Console
from rich.table import Table

REPORTS = Path(__file__).resolve().parent.parent / 'reports'


def write_report(name: str, title: str, columns: Sequence[str], rows: Sequence[Sequence[Any]],
                 notes: Sequence[str] = (), data: Any = None) -> Path:
    """Print ``rows`` as a table and write ``reports/<name>.md`` and ``.json``."""
    table = Table(title=title)
    for column in columns:
        table.add_column(column)
    for row in rows:
        table.add_row(*(str(cell) for cell in row))
    console = Console()
    console.print(table)
    for note in notes:
        console.print(note)
    REPORTS.mkdir(exist_ok=True)
    stamp = time.strftime('%Y-%m-%d %H:%M:%S')
    machine = f'{platform.machine()}, Python {platform.python_version()}'
    lines = [f'# {title}', '', f'{stamp}, {machine}', '',
             '| ' + ' | '.join(columns) + ' |', '|' + '---|' * len(columns)]
    lines += ['| ' + ' | '.join(str(cell) for cell in row) + ' |' for row in rows]
    lines += [''] + [f'- {note}' for note in notes]
    path = REPORTS / f'{name}.md'
    path.write_text('\n'.join(lines) + '\n')
    (REPORTS / f'{name}.json').write_text(json.dumps(
        {'title': title, 'time': stamp, 'columns': list(columns),
         'rows': [[cell for cell in row] for row in rows], 'data': data}, indent=1, default=str))
    console.print(f'wrote {path}')
    return path
