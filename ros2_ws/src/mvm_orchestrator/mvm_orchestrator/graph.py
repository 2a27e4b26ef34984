"""The orchestrator's hands on the graph: service calls, waits with deadlines, readings.

``GraphClient`` holds the orchestrator node's clients of the sections and the
chip and every wait its procedures need. Every wait is an awaited future
with a deadline, checked in short slices for cancel and preemption; nothing
blocks a callback. It remembers the targets it set and the sample of the
latest change, so readings are taken only past what was asked for.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable, Coroutine

from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
import numpy as np
from photonic_interfaces.srv import SetInputVector, SetPower, SetTarget
from photonic_mesh.structure import ChipStructure
from photonic_mesh.mvm import generator_setting, generator_vector
from photonic_mesh.programming import ProgrammingPlan
from photonic_mesh.verify import ReceiverFit
from photonic_ros import names
from photonic_ros.deadlines import Deadlines
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from std_srvs.srv import SetBool

from .analysis import measure
from .errors import OrchestratorError, Stopped
from .monitor import MeshMonitor, Reading
from .operations import ComposedOperations
from .planning import PSI

WAIT_SLICE_S = 0.2
CALL_ATTEMPTS = 3
SWEEP_LEAD_MIN = 8     # samples
SWEEP_ATTEMPTS = 6


class SectionClients(Node):
    """The node of the orchestrator's ~1000 section clients, on a DDS participant of its own.

    Beside the monitor's subscriptions, their reply readers made the
    participant take in messages too slowly: a probe reading a 16x16 chip's
    121 detector groups fell ~35 samples behind it with 1020 idle clients
    on its participant, and stayed within one sample without.
    """

    def __init__(self) -> None:
        context = Context()
        rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
        super().__init__('orchestrator_sections', namespace='/orchestrator', context=context)

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        self.destroy_node()
        self.context.try_shutdown()


class LazyClients(dict):
    """Each section's client of one service, made on first use.

    A program calls ``get_state`` only of a section its states do not
    account for, and ``set_power`` of the few it holds at a power: made up
    front, their ~500 clients were ~7 s of a loaded 16x16 start.
    """

    def __init__(self, node: Node, kind: Any, service: Callable[[str], str]) -> None:
        super().__init__()
        self._make = lambda s: node.create_client(kind, service(s))
        self._lock = threading.Lock()   # the executor's threads share it

    def __missing__(self, section_id: str) -> Any:
        with self._lock:
            if section_id not in self:
                self[section_id] = self._make(section_id)
            return self[section_id]


class GraphClient(ComposedOperations):
    """The sections' and the chip's services and the monitor's readings, for one node.

    The chip's clients are created on ``node`` in ``group``, the sections' on
    ``section_clients`` (see ``SectionClients``); parameters (time limits,
    sample counts) are read from ``node`` when a procedure needs them.
    """

    def __init__(self, node: Node, structure: ChipStructure, monitor: MeshMonitor,
                 group: CallbackGroup, section_clients: Node) -> None:
        self._node = node
        self.logger = node.get_logger()
        self.structure = structure
        self.monitor = monitor
        self._group = group
        self._executor: Executor | None = None
        self._deadlines = Deadlines(node, group, cancelled_error=OrchestratorError)
        sections = structure.all_section_ids
        self.pr_sections = structure.section_ids
        self.mesh_sections = tuple(s for s in self.pr_sections if s != PSI)
        self.screen = structure.screen_section_ids

        def clients(kind: Any, service: Callable[[str], str]) -> dict[str, Any]:
            return {s: section_clients.create_client(kind, service(s)) for s in sections}
        self._set_power = LazyClients(section_clients, SetPower, names.set_power)
        self._set_target = clients(SetTarget, names.set_target)
        self._change_state = clients(ChangeState,
                                     lambda s: f'{names.section_node(s)}/change_state')
        self._get_state = LazyClients(section_clients, GetState,
                                      lambda s: f'{names.section_node(s)}/get_state')
        self._set_input = node.create_client(SetInputVector, names.SET_INPUT_VECTOR,
                                             callback_group=group)
        self._set_laser = node.create_client(SetBool, names.SET_LASER, callback_group=group)
        self._chip_parameters = node.create_client(SetParameters, names.CHIP_PARAMETERS,
                                                   callback_group=group)
        self.targets: dict[str, tuple[float, int]] = {}
        # Readings are taken only past this sample: the last one a change was seen in.
        self.changed_at = -1
        # The verify step's receiver constants, once a program has them (analysis.measure).
        self.receiver_fit: ReceiverFit | None = None
        self.stop_requested: set[int] = set()   # ids of the goals a newer one preempts
        # Samples ahead of the chip a sweep's schedules start (learnt from the last calls).
        self._sweep_lead = SWEEP_LEAD_MIN
        self._seen_ready: set[Any] = set()   # clients whose server was once available

    def attach(self, executor: Executor) -> None:
        """Use ``executor`` (the one spinning the node) to resolve and wake futures."""
        self._executor = executor
        self._deadlines.attach(executor)
        self.monitor.set_waker(executor.wake)

    def param(self, name: str) -> Any:
        """Return the node's parameter ``name`` as it is now."""
        return self._node.get_parameter(name).value

    # Waiting -------------------------------------------------------------
    async def _await_in_slices(self, future: Future, timeout_s: float, what: str,
                               goal: Any = None,
                               on_slice: Callable[[], None] | None = None) -> Any:
        """Await ``future`` in short slices that check cancel and preemption."""
        deadline = time.monotonic() + timeout_s
        while True:
            self._check_goal(goal)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise OrchestratorError(f'{what}: not within {timeout_s:g} s')
            try:
                return await self._deadlines.future(future, min(WAIT_SLICE_S, remaining), what)
            except TimeoutError:
                if on_slice is not None:
                    on_slice()

    async def until(self, predicate: Callable[[], bool], timeout_s: float, what: str,
                    goal: Any = None, on_slice: Callable[[], None] | None = None) -> None:
        """Wait until ``predicate`` holds after a message (see MeshMonitor.wait_for)."""
        waiter = self.monitor.wait_for(predicate, self._executor)
        try:
            await self._await_in_slices(waiter, timeout_s, what, goal, on_slice)
        finally:
            waiter.cancel()

    async def _call(self, client: Any, request: Any, what: str, retry: bool = True) -> Any:
        """Call a service within ``service_timeout_s``, resending an idempotent request.

        Under load a server's response can be lost while the middleware
        still matches the client's reply reader ("failed to send response");
        a request that is safe to repeat is sent again, up to three times in
        the time limit.
        """
        timeout = float(self.param('service_timeout_s'))
        if client not in self._seen_ready:
            # Until a call times out: at 16x16 asking the graph before every call
            # was most of a batch's time (a server gone since is what resends are for).
            await self.until(client.service_is_ready, timeout,
                             f'{what}: service {client.srv_name} not available')
            self._seen_ready.add(client)
        attempts = CALL_ATTEMPTS if retry else 1
        for _ in range(attempts - 1):
            future = client.call_async(request)
            try:
                return await self._deadlines.future(future, timeout / attempts, what)
            except TimeoutError:
                client.remove_pending_request(future)
                self.logger.warning(f'{what}: no answer yet, sending it again')
        try:
            return await self._deadlines.future(client.call_async(request),
                                                timeout / attempts, what)
        except TimeoutError:
            self._seen_ready.discard(client)   # the next call waits for its server again
            tries = f' ({attempts} tries)' if attempts > 1 else ''
            raise TimeoutError(f'{what}: no answer within {timeout:g} s{tries}') from None

    async def _gather(self, calls: list[Coroutine[Any, Any, Any]]) -> list[Any]:
        """Run the calls as concurrent executor tasks; their results in order.

        Every call runs to its end, then the first error is raised. A task
        that ends in an exception would be raised by the executor's spin
        (and end the process), so each task returns its error instead.
        """
        assert self._executor is not None

        async def outcome(call: Coroutine[Any, Any, Any]) -> tuple[bool, Any]:
            try:
                return True, await call
            except Exception as error:
                return False, error
        tasks = [self._executor.create_task(outcome(call)) for call in calls]
        for task in tasks:   # its done callback runs as a task: the executor wakes
            task.add_done_callback(lambda _: None)
        outcomes = [await task for task in tasks]
        for ok, value in outcomes:
            if not ok:
                raise value
        return [value for _, value in outcomes]

    def _check_goal(self, goal: Any) -> None:
        if goal is None:
            return
        if goal.is_cancel_requested:
            raise Stopped('cancelled')
        if id(goal) in self.stop_requested:
            raise Stopped('preempted by a new goal')

    # Graph operations ------------------------------------------------------
    async def set_targets(self, targets: dict[str, tuple[float, int]]) -> None:
        """Give sections their (target PR, slope).

        A section already given that target, whose last state reports it, is
        not called again: a relock re-sent all 240 at 16x16.
        """
        states = self.monitor.states
        futures, sent = [], {}
        for section_id, (pr, slope) in targets.items():
            state = states.get(section_id)
            if (self.targets.get(section_id) == (pr, slope) and state is not None
                    and state.target_pr == pr and state.slope == slope):
                continue
            sent[section_id] = (pr, slope)
            futures.append(self._call(self._set_target[section_id],
                                      SetTarget.Request(target_pr=float(pr), slope=int(slope)),
                                      f'set_target of {section_id}'))
        for section_id, response in zip(sent, await self._gather(futures)):
            if not response.success:
                raise OrchestratorError(f'{section_id} refused its target: {response.message}')
        self.targets.update(sent)

    async def set_powers(self, powers: dict[str, float]) -> int:
        """Set held sections' heater powers (W); the first sample all report them."""
        sections = tuple(powers)
        futures = [self._call(self._set_power[s], SetPower.Request(power_w=float(w)),
                              f'set_power of {s}') for s, w in powers.items()]
        for section_id, response in zip(sections, await self._gather(futures)):
            if not response.success:
                raise OrchestratorError(f'{section_id} refused power {powers[section_id]}: '
                                        f'{response.message}')
        states = self.monitor.states
        await self.until(lambda: all(states[s].heater_power_w == powers[s] for s in sections),
                         float(self.param('service_timeout_s')),
                         f'waiting for {", ".join(sections)} to report their powers')
        return self._changed(max(int(states[s].sample) for s in sections))

    async def sweep(self, powers: dict[str, np.ndarray], points: int, samples: int
                    ) -> tuple[np.ndarray, int, int]:
        """Step held sections through ``powers`` (a power per point each), one call a section.

        Each point lasts ``samples + 1`` chip samples: the first reading after
        the change is skipped (the heaters settle), the others averaged. The
        schedules start ahead of the chip by twice the samples the last calls
        took; a section that got its call too late refuses it, and every
        call is sent again further ahead. Returns every detector's mean
        current per point and the first and last sample read.
        """
        every = samples + 1
        for _ in range(SWEEP_ATTEMPTS):
            before = self.monitor.latest_sample
            start = before + (self._sweep_lead if powers else 0)
            record = self.monitor.record(start + 2, start + points * every, self._executor)
            try:
                late, taken = await self._send_schedules(powers, start, every)
            except BaseException:
                record.cancel()
                raise
            if powers:   # twice what the calls took, so a slower batch still lands in time
                self._sweep_lead = max(SWEEP_LEAD_MIN, 2 * (taken - before),
                                       2 * self._sweep_lead if late else 0)
            if late:
                record.cancel()
                self.logger.info(f'sweep calls arrived after sample {start}: starting '
                                 f'{self._sweep_lead} samples ahead')
                continue
            try:
                ids, currents = await self._await_in_slices(
                    record, float(self.param('lock_timeout_s')),
                    f'reading a sweep of {points} points')
            finally:
                record.cancel()
            states = self.monitor.states
            await self.until(lambda: all(states[s].heater_power_w == p[-1]
                                         for s, p in powers.items()),
                             float(self.param('service_timeout_s')),
                             'waiting for the swept sections to report their last powers')
            rows = []
            for k in range(points):
                low = start + k * every + 2
                inside = (ids >= low) & (ids <= start + (k + 1) * every)
                if not inside.any():
                    raise OrchestratorError(f'no reading of sweep point {k} (samples {low}-'
                                            f'{start + (k + 1) * every}) arrived')
                rows.append(currents[inside].mean(axis=0))
            self._changed(int(ids[-1]))
            return np.array(rows), int(ids[0]), int(ids[-1])
        raise OrchestratorError(f'the sweep calls arrived late {SWEEP_ATTEMPTS} times '
                                f'(last lead {self._sweep_lead} samples)')

    async def _send_schedules(self, powers: dict[str, np.ndarray], start: int, every: int
                              ) -> tuple[bool, int]:
        """Send each section its schedule from ``start``: whether one came late, the latest sample.

        The latest sample is the newest any section had answered when its
        call arrived; a refusal for any reason but lateness raises.
        """
        requests = {s: SetPower.Request(power_w=float(p[-1]), schedule_w=[float(v) for v in p],
                                        start_sample=start, samples_per_point=every)
                    for s, p in powers.items()}
        responses = await self._gather([self._call(self._set_power[s], r,
                                                   f'set_power schedule of {s}')
                                        for s, r in requests.items()])
        late = False
        for section_id, response in zip(requests, responses):
            if response.success:
                continue
            if response.latest_sample < start:
                raise OrchestratorError(f'{section_id} refused its sweep: {response.message}')
            late = True
        return late, max((int(r.latest_sample) for r in responses), default=start)

    def _changed(self, sample: int) -> int:
        """Note that readings from ``sample`` on show the latest change; returns it.

        The monitor's photocurrents can lag the sections' states, so the
        latest reading it has may predate what a state already reported.
        """
        self.changed_at = max(self.changed_at, sample)
        return sample

    async def set_active(self, sections: tuple[str, ...], active: bool) -> None:
        """Activate (loops run) or deactivate (loops hold) sections; wait until they report it."""
        verb = 'activate' if active else 'deactivate'
        transition = Transition.TRANSITION_ACTIVATE if active else Transition.TRANSITION_DEACTIVATE
        wanted = State.PRIMARY_STATE_ACTIVE if active else State.PRIMARY_STATE_INACTIVE
        # A section whose last state reports the lifecycle state wanted is left
        # alone (each change is confirmed below by a state, so the monitor is not
        # behind our own). Asking all 255 at 16x16 cost a product ~4 s. Any
        # other is asked: its last state may predate a transition.
        label = 'active' if active else 'inactive'
        states = self.monitor.states
        unsure = [s for s in sections if s not in states or states[s].lifecycle_state != label]
        current = await self._gather([self._call(self._get_state[s], GetState.Request(),
                                                 f'lifecycle state of {s}') for s in unsure])
        todo = [s for s, r in zip(unsure, current) if r.current_state.id != wanted]
        futures = [self._call(self._change_state[s],
                              ChangeState.Request(transition=Transition(id=transition)),
                              f'{verb} {s}', retry=False) for s in todo]
        for section_id, response in zip(todo, await self._gather(futures)):
            if not response.success:
                raise OrchestratorError(f'{section_id} did not {verb}')
        await self.until(lambda: all(s in states and states[s].lifecycle_state == label
                                     for s in sections),
                         float(self.param('service_timeout_s')),
                         'waiting for the sections to report the lifecycle change')

    async def hold_all(self) -> None:
        """Hold every loop at its command in force; log (not raise) if that fails."""
        try:
            await self.set_active(self.structure.all_section_ids, False)
        except (OrchestratorError, TimeoutError) as error:
            self.logger.error(f'could not hold every loop: {error}')

    async def set_input_vector(self, vector: np.ndarray) -> tuple[np.ndarray, int]:
        """Apply an input; returns it as applied and the first sample read with it."""
        if self.structure.input_stage == 'generator':
            pr, slope = generator_setting(vector)
            await self.set_targets({PSI: (pr, slope)})
            settled = await self.wait_settled((PSI,), float(self.param('lock_timeout_s')),
                                              'psi loop making the input')
            return generator_vector(pr, slope), settled
        request = SetInputVector.Request(real=[float(v) for v in np.real(vector)],
                                         imag=[float(v) for v in np.imag(vector)])
        response = await self._call(self._set_input, request, 'set_input_vector')
        if not response.success:
            raise OrchestratorError(f'the chip refused the input vector: {response.message}')
        applied = np.array(response.applied_real) + 1j * np.array(response.applied_imag)
        return applied, self._changed(int(response.first_sample))

    def _settled(self, sections: tuple[str, ...], after: int) -> bool:
        states = self.monitor.states
        for s in sections:
            state = states.get(s)
            if state is None or state.sample <= after:
                return False
            target = self.targets.get(s)
            if target is not None and (abs(state.target_pr - target[0]) > 1e-12
                                       or state.slope != target[1]):
                return False
            if not (state.locked or state.saturated):
                return False
        return True

    async def wait_settled(self, sections: tuple[str, ...], timeout_s: float, what: str,
                           goal: Any = None, on_slice: Callable[[], None] | None = None,
                           after: int | None = None) -> int:
        """Wait until every section is locked or saturated on a state past ``after``.

        Returns the sample of the last state that made it so.
        """
        after = max(self.monitor.latest_sample, after if after is not None else -1)
        await self.until(lambda: self._settled(sections, after), timeout_s, what, goal,
                         on_slice)
        return self._changed(max(int(self.monitor.states[s].sample) for s in sections))

    async def samples(self, count: int, laser_on: bool = True, goal: Any = None,
                      after: int | None = None) -> Reading:
        """Mean reading of ``count`` samples past ``after`` and the last change.

        A change the chip reports the sample of passes that sample as
        ``after``: the samples since, already heard, count (the monitor keeps
        the recent ones), so the call's round trip costs none. Without
        ``after``, only samples after the latest heard count, since a change
        the chip does not report (a hold, a target) came at an unknown sample.
        """
        start = max(self.changed_at,
                    self.monitor.latest_sample if after is None else after)
        collection = self.monitor.collect(count, start, self._executor, laser_on)
        # A limit, not an estimate: a 16 x 16 graph steps a few samples per second.
        timeout = float(self.param('lock_timeout_s'))
        try:
            return await self._await_in_slices(collection, timeout,
                                               f'collecting {count} samples', goal)
        finally:
            collection.cancel()

    async def ensure_dark(self) -> None:
        """Turn the laser off for dark samples if the monitor has fewer than ``dark_samples``."""
        needed = int(self.param('dark_samples'))
        if self.monitor.dark_count >= needed:
            return
        await self._call(self._set_laser, SetBool.Request(data=False), 'laser off')
        try:
            await self.samples(needed, laser_on=False)
        finally:
            await self._call(self._set_laser, SetBool.Request(data=True), 'laser on')
        await self.samples(1, laser_on=True)

    async def set_laser_for(self, plan: ProgrammingPlan) -> None:
        """Raise the laser until the plan's brightest waveguide is at the detectors' linear top.

        Mesh chips only (the core's ``set_laser_for_plan``); the chip applies it
        from its next sample, and readings past the change count only.
        """
        linear = float(self.param('detector_linear_max_w'))
        if self.structure.input_stage != 'modulators' or linear <= 0:
            return
        watts = min(float(self.param('max_laser_power_w')), linear / plan.brightest_fraction)
        request = SetParameters.Request(
            parameters=[Parameter('laser_power_w', value=watts).to_parameter_msg()])
        response = await self._call(self._chip_parameters, request, 'laser power')
        result = response.results[0]
        if not result.successful:
            raise OrchestratorError(f'the chip refused laser power {watts} W: {result.reason}')
        self._changed(self.monitor.latest_sample + 1)

    def measure(self, reading: Reading) -> tuple[np.ndarray, np.ndarray]:
        """Output power ratios and raw receiver phases of a reading, dark subtracted."""
        return measure(reading.outputs_a, reading.receivers_a, *self.monitor.dark(),
                       self.receiver_fit)

    def worst_error(self) -> float:
        """Largest |measured PR - target| over the sections given a target."""
        errors = [abs(self.monitor.states[s].measured_pr - self.targets[s][0])
                  for s in self.targets if s in self.monitor.states]
        return float(max(errors)) if errors else float('nan')

    def locked_count(self) -> int:
        """How many PR sections report locked."""
        return sum(1 for s in self.structure.section_ids
                   if s in self.monitor.states and self.monitor.states[s].locked)
