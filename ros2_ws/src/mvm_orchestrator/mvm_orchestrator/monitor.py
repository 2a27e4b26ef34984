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
from photonic_interfaces.msg import Photocurrents, SectionState
from photonic_mesh.structure import ChipStructure
from photonic_ros import names, qos
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.task import Future

from .analysis import Reading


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


@dataclass
class _Window:
    first: int
    last: int
    future: Future
    sample_ids: list[int] = field(default_factory=list)
    detectors: list[np.ndarray] = field(default_factory=list)


# Samples the monitor keeps for a collection that starts in the past (about a
# second at 1 kHz; a call to the chip took ~23 samples at 16x16).
RECENT_SAMPLES = 1000


class MeshMonitor(Node):
    """Subscribes to every section's state and to the chip's photocurrents.

    Each sample gives the output detectors and the receivers' diodes; with
    ``all_detectors`` also every transparent detector (what a bring-up needs).
    The last ``RECENT_SAMPLES`` are kept, so a collection past a change the
    chip reported reads the samples that came while its answer travelled.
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
        self._outputs, receivers = structure.reading_indices()
        self._receivers = receivers.T   # (4, n_receivers): gp, gm, hp, hm
        self._n_detectors = len(structure.detector_ids)
        self._n_all = structure.n_transparent if all_detectors else 0
        self._dark_all = np.zeros(self._n_all)
        self._dark_outputs = np.zeros(len(self._outputs))
        self._dark_receivers = np.zeros(self._receivers.shape)
        self.dark_count = 0
        self._collections: list[_Collection] = []
        # (sample, laser on, outputs, receivers, every detector) of the latest samples.
        self._recent: deque[tuple[int, bool, np.ndarray, np.ndarray, np.ndarray]] = \
            deque(maxlen=RECENT_SAMPLES)
        self._windows: list[_Window] = []
        self._waiters: list[tuple[Callable[[], bool], Future]] = []
        for section_id in structure.all_section_ids:
            self.create_subscription(
                SectionState, names.section_state(section_id),
                lambda msg, s=section_id: self._on_state(s, msg), qos.TELEMETRY)
        self.create_subscription(Photocurrents, names.PHOTOCURRENTS, self._on_photocurrents,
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
        """Future of the mean ``Reading`` of ``samples`` complete samples past ``after``.

        Samples past ``after`` already heard (of the last ``RECENT_SAMPLES``) count.
        """
        future = Future(executor=executor)
        collection = _Collection(samples, after, laser_on, future)
        with self._lock:
            for entry in self._recent:
                if self._add(collection, *entry):
                    break
            else:
                self._collections.append(collection)
                return future
        future.set_result(self._reading(collection))
        self._wake()
        return future

    def record(self, first: int, last: int, executor: Executor) -> Future:
        """Future of the lit samples ``first..last``: their ids and every detector's currents.

        It resolves once a sample ``>= last`` arrives; a lost sample is
        simply absent (``all_detectors`` only).
        """
        future = Future(executor=executor)
        with self._lock:
            self._windows.append(_Window(first, last, future))
        return future

    def cancel_waits(self) -> None:
        """Drop every pending wait, collection and record (their futures are cancelled)."""
        with self._lock:
            futures = [f for _, f in self._waiters] + [c.future for c in self._collections] \
                + [w.future for w in self._windows]
            self._waiters.clear()
            self._collections.clear()
            self._windows.clear()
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
        values = np.asarray(message.currents_a)
        if len(values) != self._n_detectors:
            self.get_logger().error(
                f'malformed reading of sample {message.sample}: {len(values)} currents, the chip '
                f'has {self._n_detectors} detectors; ignored', throttle_duration_sec=5.0)
            return
        sample, laser_on, stamp = int(message.sample), bool(message.laser_on), \
            message.header.stamp
        currents, rx, every = values[self._outputs], values[self._receivers], values[:self._n_all]
        finished: list[tuple[Future, Any]] = []
        with self._lock:
            stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
            if sample > self.latest_sample:
                if self.latest_sample >= 0 and sample == self.latest_sample + 1:
                    self.sample_period_s = (stamp_ns - self.latest_stamp_ns) * 1e-9
                self.latest_sample, self.latest_stamp_ns = sample, stamp_ns
            if not laser_on:
                self.dark_count += 1
                self._dark_outputs += (currents - self._dark_outputs) / self.dark_count
                self._dark_receivers += (rx - self._dark_receivers) / self.dark_count
                self._dark_all += (every - self._dark_all) / self.dark_count
            if self._recent and sample <= self._recent[-1][0]:
                self._recent.clear()   # the chip started again: those were another run's
            self._recent.append((sample, laser_on, currents, rx, every))
            # Given up (a sweep sent again, a reading past its deadline): nothing more to take.
            self._collections = [c for c in self._collections if not c.future.cancelled()]
            self._windows = [w for w in self._windows if not w.future.cancelled()]
            for collection in list(self._collections):
                if self._add(collection, sample, laser_on, currents, rx, every):
                    self._collections.remove(collection)
                    finished.append((collection.future, self._reading(collection)))
            for window in list(self._windows):
                if laser_on and window.first <= sample <= window.last:
                    window.sample_ids.append(sample)
                    window.detectors.append(every)
                if sample >= window.last:
                    self._windows.remove(window)
                    finished.append((window.future, (np.array(window.sample_ids, dtype=int),
                                                     np.array(window.detectors))))
        for future, reading in finished:
            future.set_result(reading)
        self._check_waiters()
        if finished:
            self._wake()

    @staticmethod
    def _add(collection: _Collection, sample: int, laser_on: bool, currents: np.ndarray,
             rx: np.ndarray, every: np.ndarray) -> bool:
        """Add one sample to ``collection`` if it belongs; return whether it is complete."""
        if sample <= collection.after or laser_on != collection.laser_on:
            return False
        collection.outputs.append(currents)
        collection.receivers.append(rx)
        collection.detectors.append(every)
        collection.sample_ids.append(sample)
        return len(collection.outputs) >= collection.samples

    @staticmethod
    def _reading(collection: _Collection) -> Reading:
        return Reading(np.mean(collection.outputs, axis=0), np.mean(collection.receivers, axis=0),
                       min(collection.sample_ids), max(collection.sample_ids),
                       len(collection.sample_ids), np.mean(collection.detectors, axis=0))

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
