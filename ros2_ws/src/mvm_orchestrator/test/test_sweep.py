"""``GraphClient.sweep`` on a stand-in graph: schedules sent ahead, late ones resent, windows read.

The stand-in plays the chip and the sections in lockstep: each call to
``set_power`` lands ``took`` samples after it was sent, and a section that
has answered the schedule's start by then refuses it, as the node does.
"""

import asyncio
from types import SimpleNamespace

import numpy as np
from photonic_interfaces.srv import SetPower
import pytest

from mvm_orchestrator.errors import OrchestratorError
from mvm_orchestrator.graph import GraphClient, SWEEP_LEAD_MIN


class Future:
    def __init__(self, first: int, last: int) -> None:
        self.first, self.last, self.cancelled = first, last, False

    def cancel(self) -> None:
        self.cancelled = True


class LockstepStandIn:
    """What ``sweep`` uses of ``GraphClient``; ``sample`` is the chip's and the monitor's."""

    sweep = GraphClient.sweep
    _send_schedules = GraphClient._send_schedules

    def __init__(self, took: list[int], refuse: str = '') -> None:
        self.took, self.refuse = list(took), refuse
        self.sample = 100
        self.schedules: dict[str, tuple[int, int, np.ndarray]] = {}
        self.records: list[Future] = []
        self._sweep_lead = SWEEP_LEAD_MIN
        self._executor = None
        self.changed_at = -1
        self.logger = SimpleNamespace(info=lambda text: None)
        self.monitor = SimpleNamespace(record=self._record, states={})
        self.power = {'a': 0.0, 'b': 0.0}
        self._set_power = {'a': 'a', 'b': 'b'}   # the clients, here the sections' names

    def _record(self, first: int, last: int, executor: object) -> Future:
        self.records.append(Future(first, last))
        return self.records[-1]

    def _changed(self, sample: int) -> int:
        self.changed_at = max(self.changed_at, sample)
        return sample

    def param(self, name: str) -> float:
        return 1.0

    async def until(self, predicate, timeout_s: float, what: str) -> None:
        assert predicate(), what

    async def _gather(self, calls):
        self.sample += self.took.pop(0)     # the batch lands this many samples later
        self.monitor.latest_sample = self.sample
        return [await call for call in calls]

    async def _call(self, section_id: str, request: SetPower.Request, what: str):
        """Answer as a held section node does (``_power_request_error``)."""
        response = SetPower.Response(latest_sample=self.sample)
        if self.refuse:
            response.message = self.refuse
        elif request.start_sample <= self.sample:
            response.message = f'start_sample {request.start_sample} has passed'
        else:
            self.schedules[section_id] = (request.start_sample, request.samples_per_point,
                                          np.array(request.schedule_w))
            response.success = True
        return response

    async def _await_in_slices(self, record: Future, timeout_s: float, what: str):
        """Run the chip to the record's last sample: each reading is every section's power."""
        ids, currents = [], []
        while self.sample < record.last:
            for s, (start, every, p) in self.schedules.items():
                k = (self.sample - start) // every
                if k >= 0:
                    self.power[s] = float(p[min(k, len(p) - 1)])
            self.sample += 1    # the reading of the command just answered
            if self.sample >= record.first:
                ids.append(self.sample)
                currents.append([self.power['a'], self.power['b']])
        self.monitor.states = {s: SimpleNamespace(heater_power_w=v) for s, v in self.power.items()}
        return np.array(ids), np.array(currents)


def run(graph, powers, points=3, samples=2):
    graph.monitor.latest_sample = graph.sample
    return asyncio.run(graph.sweep(powers, points, samples))


def test_each_point_reads_its_own_samples_and_skips_the_first_after_a_change():
    graph = LockstepStandIn(took=[3])
    powers = {'a': np.array([0.1, 0.2, 0.3]), 'b': np.array([0.0, 0.5, 0.5])}
    rows, first, last = run(graph, powers)
    assert rows.tolist() == [[0.1, 0.0], [0.2, 0.5], [0.3, 0.5]]
    start = graph.records[0].first - 2   # the window starts two samples in
    assert start == 100 + SWEEP_LEAD_MIN
    assert (first, last) == (start + 2, start + 3 * 3) and graph.changed_at == last
    assert graph._sweep_lead == SWEEP_LEAD_MIN    # the calls took 3 samples: 8 is enough


def test_calls_that_arrive_late_are_sent_again_further_ahead():
    graph = LockstepStandIn(took=[20, 20])
    rows, _, _ = run(graph, {'a': np.array([0.1, 0.2, 0.3])})
    assert rows[:, 0].tolist() == [0.1, 0.2, 0.3]
    late, sent = (record.first - 2 for record in graph.records)
    assert late == 100 + SWEEP_LEAD_MIN and sent == 120 + 2 * 20
    assert graph.records[0].cancelled               # the late window was dropped
    assert graph._sweep_lead == 40                  # twice what the calls took


def test_a_refusal_for_another_reason_stops_the_sweep():
    graph = LockstepStandIn(took=[1], refuse='the loop is closed (active)')
    with pytest.raises(OrchestratorError, match='a refused its sweep: the loop is closed'):
        run(graph, {'a': np.array([0.1])})
    assert graph.records[0].cancelled


def test_calls_late_every_time_give_up_with_a_clear_error():
    graph = LockstepStandIn(took=[10 ** k for k in range(1, 7)])
    with pytest.raises(OrchestratorError, match='arrived late 6 times'):
        run(graph, {'a': np.array([0.1])})
