"""``make bench``'s one report: the quick run writes every section, figure and line it should."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
BENCHMARKS = REPO / 'benchmarks'
SECTIONS = ('Lock speed', 'Accuracy against the paper',
            'Against a look-up table and a global optimiser',
            "The graph's speed against the rclpy floors", 'Cost against the number of sections')
PNG = b'\x89PNG\r\n\x1a\n'
# The quick run takes 2-3 minutes on 2 cores; the bound only ends a hung run,
# inside the tests' own timeout (the module's fixture counts in its first test).
DEADLINE_S = 600
pytestmark = pytest.mark.timeout(DEADLINE_S + 60)


@pytest.fixture(scope='module')
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Run ``run_all.py --quick`` once; return its report folder and its runs folder."""
    out, runs = tmp_path_factory.mktemp('report'), tmp_path_factory.mktemp('runs')
    # A session of its own: a run ended early takes its benchmarks' graphs with it.
    process = subprocess.Popen([sys.executable, str(BENCHMARKS / 'run_all.py'), '--quick',
                                '--out', str(out), '--runs', str(runs)],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               start_new_session=True)
    try:
        text, _ = process.communicate(timeout=DEADLINE_S)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(10)
    assert process.returncode == 0, text[-6000:]
    return out, runs


def test_the_quick_report_has_every_section_measured_in_this_run(
        quick_run: tuple[Path, Path]) -> None:
    out, runs = quick_run
    text = (out / 'REPORT.md').read_text()
    headings = re.findall(r'^## (.+)$', text, flags=re.M)
    assert headings == list(SECTIONS)
    assert 'Not measured' not in text
    # Names the date, the machine and the commit it measured.
    assert time.strftime('%Y-%m-%d') in text
    assert re.search(r'\d+ cores', text) and 'commit ' in text
    # Every benchmark's table, from this run's own JSON.
    (folder,) = runs.iterdir()
    for name in ('lock_speed_ideal', 'lock_speed_paper', 'paper_summary', 'baselines',
                 'graph_lockstep', 'closed_loop_floor'):
        report = json.loads((folder / f'{name}.json').read_text())
        first_row = '| ' + ' | '.join(str(c) for c in report['rows'][0]) + ' |'
        assert first_row in text, name


def test_every_figure_the_report_shows_is_a_png_beside_it(quick_run: tuple[Path, Path]) -> None:
    out, _ = quick_run
    text = (out / 'REPORT.md').read_text()
    figures = re.findall(r'!\[[^\]]*\]\(([^)]+)\)', text)
    assert {Path(f).stem for f in figures} == {'lock_speed', 'baselines', 'graph_speed', 'cost'}
    for figure in figures:
        data = (out / figure).read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000, figure


def test_a_run_without_reports_says_what_it_could_not_measure(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, str(BENCHMARKS / 'summary.py'), str(tmp_path),
                           '--out', str(tmp_path / 'out')],
                          capture_output=True, text=True, timeout=120, cwd=BENCHMARKS)
    assert done.returncode == 1
    text = (tmp_path / 'out' / 'REPORT.md').read_text()
    assert text.count('**Not measured in this run**') == len(SECTIONS)
    assert '`lock_speed_ideal.json` is missing' in text
    assert 'not measured: Lock speed' in done.stdout
