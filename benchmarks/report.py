"""Shared output of the benchmarks: a rich table on the terminal, markdown and JSON in reports/.

``PHOTONIC_BENCH_REPORTS`` names another folder: ``run_all.py`` gives each
run a fresh one, so its summary reads only what that run measured.
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path
from typing import Any, Sequence

from rich.console import Console
from rich.table import Table

REPORTS = Path(__file__).resolve().parent.parent / 'reports'
REPORTS_ENV = 'PHOTONIC_BENCH_REPORTS'


def reports_dir() -> Path:
    """Return where reports go: ``$PHOTONIC_BENCH_REPORTS``, else ``reports/``."""
    return Path(os.environ.get(REPORTS_ENV) or REPORTS)


def machine() -> str:
    """Return the CPU, cores, memory, OS and Python of this machine, on one line."""
    cpu = platform.processor() or platform.machine()
    memory = ''
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.partition(':')[2].strip()
                break
        for line in Path('/proc/meminfo').read_text().splitlines():
            if line.startswith('MemTotal'):
                memory = f', {int(line.split()[1]) / 2 ** 20:.0f} GiB'
                break
    except OSError:
        pass
    return (f'{cpu}, {os.cpu_count()} cores{memory}, {platform.system()} {platform.release()}, '
            f'Python {platform.python_version()}')


def write_report(name: str, title: str, columns: Sequence[str], rows: Sequence[Sequence[Any]],
                 notes: Sequence[str] = (), data: Any = None) -> Path:
    """Print ``rows`` as a table and write ``<reports>/<name>.md`` and ``.json``."""
    table = Table(title=title)
    for column in columns:
        table.add_column(column)
    for row in rows:
        table.add_row(*(str(cell) for cell in row))
    console = Console()
    console.print(table)
    for note in notes:
        console.print(note)
    folder = reports_dir()
    folder.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime('%Y-%m-%d %H:%M:%S')
    lines = [f'# {title}', '', f'{stamp}, {machine()}', '',
             '| ' + ' | '.join(columns) + ' |', '|' + '---|' * len(columns)]
    lines += ['| ' + ' | '.join(str(cell) for cell in row) + ' |' for row in rows]
    lines += [''] + [f'- {note}' for note in notes]
    path = folder / f'{name}.md'
    path.write_text('\n'.join(lines) + '\n')
    (folder / f'{name}.json').write_text(json.dumps(
        {'title': title, 'time': stamp, 'columns': list(columns),
         'rows': [[cell for cell in row] for row in rows], 'notes': list(notes),
         'data': data}, indent=1, default=str))
    console.print(f'wrote {path}')
    return path
