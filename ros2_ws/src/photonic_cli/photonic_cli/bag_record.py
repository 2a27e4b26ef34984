"""
``photonic bag record`` and ``photonic bag reindex``: the commands that write bags.

``record`` runs ``photonic_ros.recorder.Recorder`` (raw keep-all
subscriptions with the QoS the publishers offer) until Ctrl-C, SIGTERM or
``--duration``, writes what its readers still hold, then closes the bag, so
it is complete (summary and final ``metadata.yaml``); it never writes into an
existing directory. ``reindex`` is ``photonic_ros.bag.recover``: it rebuilds
the summary and ``metadata.yaml`` of a bag whose recorder was killed (it
rewrites the bag).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys
import threading
import time
from typing import Optional

from photonic_ros.bag import BagError

from .bag_runtime import absolute_topic, fail, start_rclpy, Stop
from .session import SPIN_SLICE_S


def _default_output() -> Path:
    return Path('bags') / time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


def run_record(args: argparse.Namespace, stop_event: Optional[threading.Event] = None) -> int:
    """Run ``photonic bag record``: until a signal, ``--duration`` or ``stop_event``."""
    if bool(args.all) == bool(args.topics):
        return fail('record', 'give either -a (every topic) or the topics to record')
    directory = Path(args.output) if args.output else _default_output()
    if directory.exists() or directory.is_symlink():
        return fail('record', f'{directory} already exists: a bag is always written to a new '
                    'directory, nothing is overwritten')
    from photonic_ros.recorder import drain, DRAIN_WARNING, Recorder
    from photonic_ros.runner import make_executor, spin_until_stopped

    context = start_rclpy()
    recorder = executor = None
    code = 0
    try:
        with Stop(stop_event) as stop:
            recorder = Recorder(directory, node_name='photonic_bag_recorder', context=context,
                                topics=None if args.all else args.topics,
                                exclude=args.exclude_regex,
                                include_hidden=args.include_hidden_topics, depth=0)
            executor = make_executor('events', context)
            executor.add_node(recorder)
            print(f'photonic bag record: recording to {directory} (Ctrl-C to stop)',
                  flush=True)
            end = math.inf if args.duration is None else time.monotonic() + args.duration
            spin_until_stopped(executor, context, SPIN_SLICE_S,
                               until=lambda: stop.stopped or time.monotonic() >= end)
            if not drain(executor, recorder):
                print(f'photonic bag record: warning: {DRAIN_WARNING}', file=sys.stderr,
                      flush=True)
    except (BagError, OSError) as error:
        code = fail('record', error)
    finally:
        if executor is not None:
            executor.shutdown()
        if recorder is not None:
            recorder.destroy_node()  # closes the bag: summary and final metadata.yaml
        context.try_shutdown()
    if recorder is not None:
        counts = recorder.counts
        print(f'photonic bag record: wrote {directory}: {sum(counts.values())} messages on '
              f'{len(counts)} topics', flush=True)
        if not args.all:
            unseen = sorted(set(absolute_topic(t) for t in args.topics) - set(counts))
            if unseen:
                print(f'photonic bag record: warning: no publisher of {", ".join(unseen)} '
                      'was seen', file=sys.stderr)
    return code


def run_reindex(args: argparse.Namespace) -> int:
    """Run ``photonic bag reindex``: ``photonic_ros.bag.recover`` on a bag directory."""
    from photonic_ros.bag import recover
    try:
        report = recover(args.bag)
    except BagError as error:
        return fail('reindex', error)
    state = 'was complete' if report.was_complete else (
        f'was unfinished ({report.dropped_bytes} bytes of a torn tail dropped)')
    print(f'photonic bag reindex: {report.directory} {state}: {report.message_count} messages '
          f'on {len(report.topic_counts)} topics', flush=True)
    return 0
