"""What the orchestrator hears from the graph: section states and output readings.

``MeshMonitor`` holds every high-rate subscription of the orchestrator and
runs on its own EventsExecutor thread (it serves messages in arrival order;
the wait-set executors starve the last of many busy subscriptions). The
orchestrator's procedures wait on it through ``wait_for``: a predicate
checked after every message, resolving an rclpy Future on the orchestrator's
executor, which is then woken. Nothing here blocks.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import threading
from typing import Any, Callable

import numpy as np
from photonic_interfaces.msg import Photocurrents, ReceiverReadings, SectionState
from photonic_mesh.structure import ChipStructure, detector_group
from photonic_ros import names, qos
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.task import Future

from .analysis import Reading

RECEIVER_FIELDS = ('g_plus_a', 'g_minus_a', 'h_plus_a', 'h_minus_a')


@dataclass
class _Collection:
    samples: int
    after: int
    laser_on: bool
    future: Future
    outputs: list[np.ndarray] = field(default_factory=list)
    receivers: list[np.ndarray] = field(default_factory=list)
    detectors: list[np.ndarray] = field(default_factory=list)
    sample_ids: list[int] = field(default_factory=list)


class MeshMonitor(Node):
    """Subscribes to every section's state, the output detectors and the receivers.

    With ``all_detectors`` it reads every detector group (what a bring-up
    needs), at the cost of one message per MZI and sample more.
    """

    def __init__(self, structure: ChipStructure, pr_window: int = 10,
                 all_detectors: bool = False, **kwargs: Any) -> None:
        super().__init__('orchestrator_monitor', namespace='/orchestrator', **kwargs)
        self.structure = structure
        self._lock = threading.Lock()
        self._wake: Callable[[], None] = lambda: None
        self.states: dict[str, SectionState] = {}
        self._pr_window = pr_window
        # ((target, slope, locked), measured PR) of each section's newest run of
        # active states that agree on target, slope and lock.
        self._prs: dict[str, deque[tuple[tuple[float, int, bool], float]]] = {
            s: deque(maxlen=pr_window) for s in structure.all_section_ids}
        self.latest_sample = -1
        self.latest_stamp_ns = 0
        self.sample_period_s = 0.0
        outputs = structure.output_detectors
        self._output_slot = {d: m for m, d in enumerate(outputs)}
        self._pending: dict[int, dict[str, Any]] = {}
        transparent = structure.detector_ids[:structure.n_transparent]
        self._all_slot = ({d: k for k, d in enumerate(transparent)} if all_detectors else {})
        self._groups = sorted({detector_group(d) for d in outputs + tuple(self._all_slot)})
        self._dark_all = np.zeros(len(self._all_slot))
        self._receiver_ids = structure.receiver_ids
        self._dark_outputs = np.zeros(len(outputs))
        self._dark_receivers = np.zeros((4, len(self._receiver_ids)))
        self.dark_count = 0
        self._collections: list[_Collection] = []
        self._waiters: list[tuple[Callable[[], bool], Future]] = []
        for section_id in structure.all_section_ids:
            self.create_subscription(
                SectionState, names.section_state(section_id),
                lambda msg, s=section_id: self._on_state(s, msg), qos.TELEMETRY)
        for group in self._groups:
            self.create_subscription(Photocurrents, names.photocurrents(group),
                                     self._on_photocurrents, qos.LOCKSTEP)
        if self._receiver_ids:
            self.create_subscription(ReceiverReadings, names.RECEIVERS, self._on_receivers,
                                     qos.LOCKSTEP)

    def set_waker(self, wake: Callable[[], None]) -> None:
        """Call ``wake`` after resolving a future (wakes the orchestrator's executor)."""
        self._wake = wake

    # Queries -------------------------------------------------------------
    def pr_mean(self, section_id: str) -> float:
        """Mean measured PR of a section's last ``pr_window`` active states (NaN if none).

        Only states that agree with the newest on target, slope and lock
        count, and none from before the loop last held: states come every
        ``state_every`` samples and on each change, and a lagging monitor can
        lose some (``qos.TELEMETRY``'s depth), so their samples say nothing of
        where a lock began; the lock flag does.
        """
        with self._lock:
            entries = list(self._prs[section_id])
        if not entries:
            return float('nan')
        return float(np.mean([pr for _, pr in entries]))

    def dark(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean dark currents of the output detectors and the receivers' diodes."""
        with self._lock:
            return self._dark_outputs.copy(), self._dark_receivers.copy()

    def dark_all(self) -> np.ndarray:
        """Mean dark currents of every transparent detector (``all_detectors`` only)."""
        with self._lock:
            return self._dark_all.copy()

    def wait_for(self, predicate: Callable[[], bool], executor: Executor) -> Future:
        """Future resolved (on ``executor``) once ``predicate()`` holds after a message."""
        future = Future(executor=executor)
        with self._lock:
            self._waiters.append((predicate, future))
        # Only the new one: checking every waiter here made a program's 255 calls
        # at once ask service_is_ready ~32000 times (a fifth of its main thread).
        if predicate():
            future.set_result(True)   # dropped from the list at the next check
            self._wake()
        return future

    def collect(self, samples: int, after: int, executor: Executor,
                laser_on: bool = True) -> Future:
        """Future of the mean ``Reading`` of ``samples`` complete samples past ``after``."""
        future = Future(executor=executor)
        with self._lock:
            self._collections.append(_Collection(samples, after, laser_on, future))
        return future

    def cancel_waits(self) -> None:
        """Drop every pending wait and collection (their futures are cancelled)."""
        with self._lock:
            futures = [f for _, f in self._waiters] + [c.future for c in self._collections]
            self._waiters.clear()
            self._collections.clear()
        for future in futures:
            future.cancel()
        self._wake()

    # Callbacks -----------------------------------------------------------
    def _on_state(self, section_id: str, message: SectionState) -> None:
        with self._lock:
            self.states[section_id] = message
            prs = self._prs[section_id]
            key = (float(message.target_pr), int(message.slope), bool(message.locked))
            if not message.active or (prs and prs[-1][0] != key):
                prs.clear()
            if message.active and not np.isnan(message.measured_pr):
                prs.append((key, float(message.measured_pr)))
        self._check_waiters()

    def _on_photocurrents(self, message: Photocurrents) -> None:
        pairs = list(zip(message.detector_ids, message.currents_a))
        slots = {self._output_slot[d]: c for d, c in pairs if d in self._output_slot}
        every = {self._all_slot[d]: c for d, c in pairs if d in self._all_slot}
        self._merge(message.sample, message.laser_on, message.header.stamp, outputs=slots,
                    detectors=every)

    def _on_receivers(self, message: ReceiverReadings) -> None:
        index = {r: i for i, r in enumerate(message.receiver_ids)}
        order = [index[r] for r in self._receiver_ids]
        diodes = np.array([np.asarray(getattr(message, f))[order] for f in RECEIVER_FIELDS])
        self._merge(message.sample, message.laser_on, message.header.stamp, receivers=diodes)

    def _merge(self, sample: int, laser_on: bool, stamp: Any,
               outputs: dict[int, float] | None = None,
               receivers: np.ndarray | None = None,
               detectors: dict[int, float] | None = None) -> None:
        finished: list[tuple[Future, Reading]] = []
        with self._lock:
            entry = self._pending.setdefault(sample, {'outputs': {}, 'receivers': None,
                                                      'detectors': {}, 'laser_on': laser_on})
            if outputs:
                entry['outputs'].update(outputs)
            if detectors:
                entry['detectors'].update(detectors)
            if receivers is not None:
                entry['receivers'] = receivers
            complete = (len(entry['outputs']) == len(self._output_slot)
                        and len(entry['detectors']) == len(self._all_slot)
                        and (entry['receivers'] is not None or not self._receiver_ids))
            if not complete:
                return
            del self._pending[sample]
            for old in [k for k in self._pending if k < sample - 1000]:
                del self._pending[old]
            stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
            if sample > self.latest_sample:
                if self.latest_sample >= 0 and sample == self.latest_sample + 1:
                    self.sample_period_s = (stamp_ns - self.latest_stamp_ns) * 1e-9
                self.latest_sample, self.latest_stamp_ns = sample, stamp_ns
            currents = np.array([entry['outputs'][m] for m in range(len(self._output_slot))])
            rx = (entry['receivers'] if entry['receivers'] is not None
                  else np.zeros((4, 0)))
            every = np.array([entry['detectors'][k] for k in range(len(self._all_slot))])
            if not entry['laser_on']:
                self.dark_count += 1
                self._dark_outputs += (currents - self._dark_outputs) / self.dark_count
                self._dark_receivers += (rx - self._dark_receivers) / self.dark_count
                self._dark_all += (every - self._dark_all) / self.dark_count
            for collection in list(self._collections):
                if sample <= collection.after or entry['laser_on'] != collection.laser_on:
                    continue
                collection.outputs.append(currents)
                collection.receivers.append(rx)
                collection.detectors.append(every)
                collection.sample_ids.append(sample)
                if len(collection.outputs) >= collection.samples:
                    self._collections.remove(collection)
                    finished.append((collection.future, Reading(
                        np.mean(collection.outputs, axis=0),
                        np.mean(collection.receivers, axis=0),
                        min(collection.sample_ids), max(collection.sample_ids),
                        len(collection.sample_ids), np.mean(collection.detectors, axis=0))))
        for future, reading in finished:
            future.set_result(reading)
        self._check_waiters()
        if finished:
            self._wake()

    def _check_waiters(self) -> None:
        with self._lock:
            waiters = list(self._waiters)
        done = []
        for predicate, future in waiters:
            if future.done():
                done.append((predicate, future))
            elif predicate():
                future.set_result(True)
                done.append((predicate, future))
        if done:
            with self._lock:
                self._waiters = [w for w in self._waiters if w not in done]
            self._wake()
