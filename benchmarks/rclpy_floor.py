"""Bare rclpy lockstep floors: the graph's messages with no physics and no control maths.

A stepper process publishes a tick's readings and publishes the next tick
once each of K responders answered with a HeaterCommand; the K responders
are nodes in this process on the EventsExecutor. Patterns:

* ``shared``: one small reading (3 currents), one command topic shared by
  all (the section id in each message): the floor the graph's goal is set
  against;
* ``per_section``: the small reading, a command topic per responder;
* ``graph``: the graph's own topics for an N x N mesh: every detector's
  current in one message a sample (as ``/chip/photocurrents``), each
  responder answering on its section's command topic and publishing a
  SectionState every ``--state-every`` samples.

Run: ``python benchmarks/rclpy_floor.py [--sizes 4,8,16] [--patterns shared,graph]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import rclpy
from rclpy.node import Node

from photonic_interfaces.msg import HeaterCommand, Photocurrents, SectionState
from photonic_mesh.structure import make_structure
from photonic_ros import qos
from photonic_ros.runner import make_executor, slicer

from report import write_report

PATTERNS = ('shared', 'per_section', 'graph')
PREFIX = '/floor'
READING = f'{PREFIX}/reading'
DEADLINE_S = 600.0
RESEND_S = 2.0


@dataclass(frozen=True)
class Responder:
    """One responder: its id, where it answers and publishes its state."""

    section_id: str
    command_topic: str
    state_topic: str | None


@dataclass(frozen=True)
class Pattern:
    """The reading's size (currents) and the responders of a floor."""

    currents: int
    responders: tuple[Responder, ...]


def make_pattern(name: str, n_modes: int, state_every: int) -> Pattern:
    """Return the topics of pattern ``name`` for the sections of an N x N Clements mesh."""
    if name not in PATTERNS:
        raise ValueError(f'unknown pattern {name!r}: allowed are {", ".join(PATTERNS)}')
    structure = make_structure('mesh', n_modes, 'clements')
    sections = structure.all_section_ids
    if name != 'graph':
        return Pattern(3, tuple(
            Responder(s, f'{PREFIX}/commands' if name == 'shared'
                      else f'{PREFIX}/{s}/heater_command', None) for s in sections))
    return Pattern(len(structure.detector_ids), tuple(
        Responder(s, f'{PREFIX}/{s}/heater_command',
                  f'{PREFIX}/{s}/state' if state_every else None) for s in sections))


class Stepper(Node):
    """Publishes tick k once every responder answered tick k - 1."""

    def __init__(self, pattern: Pattern, **kwargs) -> None:
        super().__init__('floor_stepper', **kwargs)
        self.pattern = pattern
        self.sample = 0
        self.resends = 0
        self.answers: set[str] = set()
        self.reading = self.create_publisher(Photocurrents, READING, qos.LOCKSTEP_PUB)
        self.command_subscriptions = {
            topic: self.create_subscription(HeaterCommand, topic, self._on_command, qos.LOCKSTEP)
            for topic in sorted({r.command_topic for r in pattern.responders})}

    def connected(self) -> bool:
        """Return whether the reading has its readers and every command topic a writer."""
        writers: dict[str, int] = {}
        for responder in self.pattern.responders:
            writers[responder.command_topic] = writers.get(responder.command_topic, 0) + 1
        # Both counts are matches (not the graph's lists), so no first message is lost.
        return (self.reading.get_subscription_count() >= len(self.pattern.responders)
                and all(self.command_subscriptions[t].get_publisher_count() >= n
                        for t, n in writers.items()))

    def publish(self) -> None:
        """Publish the current tick's reading."""
        self.reading.publish(Photocurrents(sample=self.sample, laser_on=True,
                                           currents_a=[1e-7] * self.pattern.currents))

    def _on_command(self, msg: HeaterCommand) -> None:
        if msg.sample != self.sample:
            return
        self.answers.add(msg.section_id)
        if len(self.answers) == len(self.pattern.responders):
            self.answers.clear()
            self.sample += 1
            self.publish()


class FloorResponder(Node):
    """Answers each tick's reading."""

    def __init__(self, responder: Responder, index: int, state_every: int, **kwargs) -> None:
        super().__init__(f'floor_responder_{index}', **kwargs)
        self.responder = responder
        self.state_every = state_every
        self.publisher = self.create_publisher(HeaterCommand, responder.command_topic,
                                               qos.LOCKSTEP_PUB)
        self.state = (self.create_publisher(SectionState, responder.state_topic, qos.LOCKSTEP)
                      if responder.state_topic else None)
        self.create_subscription(Photocurrents, READING, self._on_reading, qos.LOCKSTEP)

    def _on_reading(self, msg: Photocurrents) -> None:
        sample = int(msg.sample)
        self.publisher.publish(HeaterCommand(sample=sample, section_id=self.responder.section_id,
                                             voltage_v=1.0))
        if self.state is not None and sample % self.state_every == 0:
            self.state.publish(SectionState(sample=sample,
                                            section_id=self.responder.section_id))


def run_stepper(pattern: Pattern, ticks: int) -> float:
    """Wait for the responders, step ``ticks`` ticks, return ticks/s (in the stepper process)."""
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        stepper = Stepper(pattern, context=context)
        executor = make_executor('events', context)
        executor.add_node(stepper)
        deadline = time.monotonic() + DEADLINE_S
        while not stepper.connected():
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError('the responders did not connect')
        stepper.publish()
        start = time.perf_counter()
        last = (stepper.sample, time.monotonic())
        spin = slicer(executor, 0.05)   # as the graph's nodes spin (photonic_ros.runner)
        while stepper.sample < ticks and time.monotonic() < deadline:
            spin()
            if stepper.sample != last[0]:
                last = (stepper.sample, time.monotonic())
            elif time.monotonic() - last[1] > RESEND_S:
                # A writer's half of a match can lag its reader's: send the tick again.
                stepper.publish()
                stepper.resends += 1
                last = (stepper.sample, time.monotonic())
        elapsed = time.perf_counter() - start
        if stepper.resends:
            print(f'{stepper.resends} ticks sent again after {RESEND_S:g} s', file=sys.stderr)
        executor.shutdown()
        stepper.destroy_node()
        return stepper.sample / elapsed
    finally:
        rclpy.try_shutdown(context=context)


def ticks_per_second(pattern_name: str, n_modes: int, ticks: int, state_every: int = 1
                     ) -> float:
    """Lockstep ticks/s of one floor: the responders here, the stepper in a child process."""
    pattern = make_pattern(pattern_name, n_modes, state_every)
    context = rclpy.Context()
    rclpy.init(context=context)
    nodes = []
    stepper = subprocess.Popen(
        [sys.executable, str(Path(__file__).resolve()), '--stepper', pattern_name,
         '--sizes', str(n_modes), '--ticks', str(ticks), '--state-every', str(state_every)],
        stdout=subprocess.PIPE, text=True, env=os.environ.copy())
    try:
        nodes = [FloorResponder(r, i, state_every, context=context)
                 for i, r in enumerate(pattern.responders)]
        executor = make_executor('events', context)
        for node in nodes:
            executor.add_node(node)
        deadline = time.monotonic() + DEADLINE_S
        spin = slicer(executor, 0.1)
        while stepper.poll() is None and time.monotonic() < deadline:
            spin()
        if stepper.poll() is None:
            raise RuntimeError(f'the {pattern_name} floor did not finish in {DEADLINE_S:g} s')
        output = stepper.stdout.read()
        if stepper.returncode != 0:
            raise RuntimeError(f'the {pattern_name} floor stepper failed ({stepper.returncode})')
        executor.shutdown()
        return float(json.loads(output.strip().splitlines()[-1])['ticks_per_s'])
    finally:
        if stepper.poll() is None:
            stepper.kill()
        stepper.wait(10)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def main() -> None:
    """Run the floors and write reports/rclpy_floor.md (or, as --stepper, one stepper)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sizes', default='4,8,16', help='mesh sizes N (sections of N x N)')
    parser.add_argument('--patterns', default=','.join(PATTERNS))
    parser.add_argument('--ticks', type=int, default=300)
    parser.add_argument('--state-every', type=int, default=1,
                        help='graph pattern: a state every this many samples (0: none)')
    parser.add_argument('--stepper', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.stepper:
        pattern = make_pattern(args.stepper, int(args.sizes), args.state_every)
        print(json.dumps({'ticks_per_s': run_stepper(pattern, args.ticks)}), flush=True)
        return
    patterns = args.patterns.split(',')
    rows = []
    for n in (int(s) for s in args.sizes.split(',')):
        sections = len(make_pattern('shared', n, 0).responders)
        rows.append([n, sections] + [f'{ticks_per_second(p, n, args.ticks, args.state_every):.0f}'
                                     for p in patterns])
    write_report('rclpy_floor', 'Bare rclpy lockstep floors (ticks/s)',
                 ['N', 'sections'] + patterns, rows,
                 notes=['Responders: K nodes in one process on the EventsExecutor; the stepper '
                        'in a second process.'])


if __name__ == '__main__':
    main()
