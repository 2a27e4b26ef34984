"""
``photonic bag info``: what ``ros2 bag info`` prints, from the files' summaries.

Files, size, duration, start and end, message count and, per topic, type,
count and serialization format; what ``metadata.yaml`` and the data files
disagree on goes to stderr as warnings.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Optional, Sequence

from .bag_reader import BadBag, BagInfo, open_bag
from .bag_runtime import fail


def _human_size(size: int) -> str:
    value = float(size)
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if value < 1024 or unit == 'GiB':
            return f'{size} B' if unit == 'B' else f'{value:.1f} {unit}'
        value /= 1024
    return f'{size} B'


def _time_text(nanoseconds: Optional[int]) -> str:
    if nanoseconds is None:
        return 'none (no messages)'
    seconds, rest = divmod(nanoseconds, 1_000_000_000)
    local = time.strftime('%b %e %Y %H:%M:%S', time.localtime(seconds))
    return f'{local}.{rest:09d} ({seconds}.{rest:09d})'


def format_info(info: BagInfo) -> str:
    """Render ``info`` as ``ros2 bag info`` prints it."""
    pad = ' ' * 19

    def row(label: str, values: Sequence[str]) -> list[str]:
        first = f'{label + ":":<19}{values[0] if values else ""}'
        return [first.rstrip(), *(pad + value for value in values[1:])]

    duration_s = info.duration_ns / 1e9
    lines = [
        *row('Files', [f.path.name for f in info.files]),
        *row('Bag size', [_human_size(info.size)]),
        *row('Storage id', [info.storage_id]),
        *row('ROS Distro', [info.ros_distro or 'unknown']),
        *row('Duration', [f'{duration_s:.9f}s']),
        *row('Start', [_time_text(info.start_ns)]),
        *row('End', [_time_text(info.end_ns)]),
        *row('Messages', [str(info.message_count)]),
        *row('Topic information', [
            f'Topic: {t.name} | Type: {t.type_name} | Count: {t.count} | '
            f'Serialization Format: {t.serialization_format}' for t in info.topics]),
    ]
    return '\n'.join(lines)


def run_info(args: argparse.Namespace) -> int:
    """Run ``photonic bag info``."""
    try:
        info = open_bag(args.bag)
    except BadBag as error:
        return fail('info', error)
    print(format_info(info), flush=True)
    for warning in info.warnings:
        print(f'photonic bag info: warning: {warning}', file=sys.stderr)
    return 0
