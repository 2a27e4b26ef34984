"""
``photonic bag check``: whether every per-sample topic of a bag is whole.

For each topic with a message per chip sample (photocurrents, receiver
readings, heater commands) or per ``truth_every`` samples (ground truth):
the messages, the first and last sample and the samples missing in between,
read from each message's ``sample`` field. What ``metadata.yaml`` and the
data files disagree on (counts, types) is reported too. Exit 0 when nothing
is missing, 1 when something is or the bag cannot be read.
"""

from __future__ import annotations

import argparse
import sys

from photonic_ros.bag.gaps import SampleGaps
from photonic_ros.cdr_fields import header_sample

from .bag_reader import BadBag, iter_messages, open_bag
from .bag_runtime import fail


def run_check(args: argparse.Namespace) -> int:
    """Run ``photonic bag check``."""
    try:
        info = open_bag(args.bag)
        gaps = SampleGaps()
        watched = [t.name for t in info.topics if gaps.watch(t.name, t.type_name)]
        unreadable = set()
        for topic, _, data in iter_messages(info, watched):
            sample = header_sample(data)
            if sample is None:
                unreadable.add(topic)
            else:
                gaps.add(topic, sample)
    except BadBag as error:
        return fail('check', error)
    width = max((len(name) for name in watched), default=5)
    print(f'{"topic":<{width}}  {"messages":>8}  {"first":>8}  {"last":>8}  {"missing":>7}')
    for name in watched:
        samples = gaps.topics[name]
        first = '-' if samples.first is None else samples.first
        last = '-' if samples.last is None else samples.last
        print(f'{name:<{width}}  {samples.count:>8}  {first:>8}  {last:>8}  '
              f'{samples.missing():>7}')
    problems = gaps.report() + [f'{topic}: messages that are not plain CDR'
                                for topic in sorted(unreadable)] + list(info.warnings)
    for problem in problems:
        print(f'photonic bag check: {problem}', file=sys.stderr)
    missing = sum(s.missing() for s in gaps.topics.values())
    print(f'{missing} messages missing on {len(watched)} per-sample topics'
          + ('' if not info.warnings else f'; {len(info.warnings)} disagreements with '
             'metadata.yaml'), flush=True)
    return 1 if problems else 0
