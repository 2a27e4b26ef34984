"""Run every benchmark with its defaults (``make bench``); reports go to reports/."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHMARKS = ('lock_speed.py', 'closed_loop_floor.py', 'calibration_chooser.py',
              'paper_figures.py')


def main() -> int:
    """Run each benchmark in turn; the exit code is the first failure's."""
    for script in BENCHMARKS:
        print(f'== {script}', flush=True)
        code = subprocess.call([sys.executable, str(HERE / script)], cwd=HERE)
        if code:
            return code
    return 0


if __name__ == '__main__':
    sys.exit(main())
