"""The orchestrator node: program a unitary, calibrate the receivers, run products.

Interfaces (all under ``/orchestrator``):

- action ``program`` (photonic_interfaces/action/ProgramMesh): validate the
  matrix, plan every section's target and slope for a calibration vector
  (the core's chooser on mesh chips, the paper's ``[1, 1]/sqrt(2)`` made by
  the psi loop on the paper chip), lock, calibrate the coherent receivers,
  estimate the fidelity from the sections' measured PRs. Feedback: sections
  locked and the worst PR error. A new goal preempts the running one; cancel
  holds every loop at its command in force.
- service ``multiply`` (photonic_interfaces/srv/MatrixVectorProduct): hold
  the loops, apply the input, settle, average the output detectors and the
  receivers, compare with ``U x``. Past ``relock_period_s`` of chip time
  since the last lock it first re-locks with the calibration vector.
- service ``calibrate_receivers`` (std_srvs/Trigger): run the receivers'
  calibration again on the programmed mesh.
- service ``characterise`` (photonic_interfaces/srv/Characterise), mesh
  chips started with ``characterisation: true``: the bring-up of
  photonic_mesh.characterisation run through the graph (each sweep point:
  ``set_power`` on the swept sections, then the mean of every detector,
  dark subtracted); later programs plan for the measured mesh
  (photonic_mesh.correction), and the model is published, latched, on
  ``passive_model``.
- service ``verify`` (photonic_interfaces/srv/Verify), mesh chips: hold the
  loops, apply probe vectors, reconstruct the realised matrix from the output
  detectors and the receivers (photonic_mesh.verify), re-lock. ``program``
  ends with it, and its result's estimated fidelity is this measurement.

Receiver calibration (DESIGN.md, Supplement 1): on the paper chip the psi
loop makes ``[1, 0]`` (PR(A) = 1, the extremum) and the theta loop locks
PR(C) = 1/2, where ``chi_C`` can only be 0; the offset is the circular mean
of the readings. On a mesh chip the receivers sit behind the output phase
screen: with the screen heaters off (``set_power`` 0) and the mesh locked,
``chi`` before the screen is known from the locked sections' model, and the
offset (hybrid phase plus the screen's phase at zero drive, which the chip
cannot tell apart: its output reference, see photonic_mesh.mvm) is the
circular mean of measured minus known. Then the screen's loops lock every
receiver to ``chi(U x_cal)`` plus its offset, and one correction pass takes
the residual from the full Eq. 4 reading: the full U, output phases
included, is set against that reference.

Every wait is an awaited future with a deadline; nothing blocks a callback.
"""

from __future__ import annotations

from dataclasses import dataclass
import threading
import time
from typing import Any, Callable, Coroutine

from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
import numpy as np
from photonic_interfaces.action import ProgramMesh
from photonic_interfaces.msg import PassiveModel as PassiveModelMsg
from photonic_interfaces.srv import Characterise, MatrixVectorProduct, SetInputVector, \
    SetPower, SetTarget, Verify
from photonic_mesh.characterisation import Characterisation, Characteriser, SetInput
from photonic_mesh.chip import make_structure
from photonic_mesh.correction import fit_phases, PassiveModel, plan_device_targets
from photonic_mesh.mesh import decompose, MeshPhases
from photonic_mesh.metrics import fidelity, fidelity_free_output_phases, wrap_phase
from photonic_mesh.mvm import (estimated_unitary, generator_setting, generator_vector,
                               known_receiver_chi, PAPER_CALIBRATION, product_result,
                               ProductResult, receiver_amplitudes,
                               receiver_offsets, relative_phases, screen_setpoints,
                               with_output_phases)
from photonic_mesh.programming import choose_calibration_vector, plan_targets, ProgrammingPlan
from photonic_mesh.validation import check_unitary, check_vector
from photonic_mesh.verify import compare, probe_vectors, reconstruct, Verification
from photonic_ros import names, qos
from photonic_ros.params import descriptor
from rcl_interfaces.srv import SetParameters
from rclpy.action import ActionServer, CancelResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from std_srvs.srv import SetBool, Trigger

from .analysis import measure
from .monitor import MeshMonitor, Reading

PSI = 'gen_r0_psi'
WAIT_SLICE_S = 0.2
CALL_ATTEMPTS = 3


class OrchestratorError(Exception):
    """A request that cannot be carried out; the message says why."""


class _Stopped(Exception):
    """The running goal was cancelled or preempted."""


@dataclass
class Programmed:
    """What the mesh is programmed to (kept only after a successful lock)."""

    unitary: np.ndarray
    phases: MeshPhases
    plan: ProgrammingPlan
    receiver_offsets: np.ndarray
    locked_sample: int
    screen_targets: dict[str, tuple[float, int]]
    calibration_sample: int


def _parameter_table() -> list[tuple[str, Any, Any]]:
    return [
        ('chip', 'paper', descriptor(
            "Chip kind, as the chip node's 'chip' parameter.", read_only=True,
            constraints='paper or mesh')),
        ('n_modes', 2, descriptor('Modes of the chip.', read_only=True, int_range=(2, 64))),
        ('topology', 'clements', descriptor('Mesh topology of the chip.', read_only=True,
                                            constraints='clements or reck')),
        ('seed', 0, descriptor('Seed of the calibration-vector chooser.',
                               int_range=(0, 2 ** 31 - 1))),
        ('lock_timeout_s', 120.0, descriptor(
            'Wall-clock limit (s) for the mesh to lock and for every wait on chip samples; '
            'goals may ask for less.',
            float_range=(0.1, 3600.0))),
        ('service_timeout_s', 10.0, descriptor(
            'Wall-clock limit for one service call of the graph (s).',
            float_range=(0.1, 600.0))),
        ('settle_samples', 20, descriptor(
            'Samples waited after an input change before readings are averaged.',
            int_range=(0, 100000))),
        ('average_samples', 100, descriptor('Samples averaged per product reading.',
                                            int_range=(1, 100000))),
        ('calibration_samples', 200, descriptor(
            'Samples averaged to calibrate the receivers.', int_range=(1, 100000))),
        ('dark_samples', 16, descriptor(
            'Laser-off samples the orchestrator needs for its dark currents; it turns '
            'the laser off for them if the chip start did not give enough.',
            int_range=(1, 100000))),
        ('record', True, descriptor('Record every topic of the graph to a new bag.',
                                    read_only=True)),
        ('bag_dir', 'bags', descriptor('Folder the bags go to (relative to the working '
                                       'directory).', read_only=True)),
        ('run_name', 'run', descriptor('What the run is; part of the bag name.',
                                       read_only=True)),
        ('detector_linear_max_w', 1e-3, descriptor(
            "Datasheet top of the transparent detectors' linear range (W, paper Fig. 3b): "
            "on mesh chips a program sets the chip's laser so the plan's brightest waveguide "
            'reaches it, for the best signal in the linear range; 0 leaves the laser alone.',
            float_range=(0.0, 1.0))),
        ('max_laser_power_w', 10e-3, descriptor(
            'Most light the laser may put into the chip (W), as the chip allows.',
            float_range=(1e-6, 1.0))),
        ('characterisation', False, descriptor(
            'Read every detector group so the characterise service can run (one more '
            'message per MZI and sample for the orchestrator).', read_only=True)),
        ('power_per_2pi_w', 50e-3, descriptor(
            "Heaters' nominal power per 2 pi phase (W, datasheet) for the bring-up sweeps.",
            float_range=(1e-6, 10.0))),
        ('heater_p_max_w', 0.2, descriptor(
            "Heaters' nominal power range (W, datasheet); the sweeps stay inside it.",
            float_range=(1e-6, 100.0))),
        ('verify_probes', 0, descriptor(
            'Probe vectors of the verify step at the end of program (0: max(3 N, 24)).',
            int_range=(0, 100000))),
        ('verify_samples', 20, descriptor('Samples averaged per verify probe.',
                                          int_range=(1, 100000))),
        ('relock_period_s', 10.0, descriptor(
            'Chip time (s) after which a product first re-locks with the calibration '
            'vector; 0 never re-locks.', float_range=(0.0, 1e6))),
    ]


class Orchestrator(Node):
    """Programs the mesh and runs matrix-vector products (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('orchestrator', **kwargs)
        for name, default, desc in _parameter_table():
            self.declare_parameter(name, default, desc)
        value = self.get_parameter
        self.chip_kind = str(value('chip').value)
        self.structure = make_structure(self.chip_kind, int(value('n_modes').value),
                                        str(value('topology').value))
        self.n_modes = self.structure.layout.n_modes
        self.monitor = MeshMonitor(self.structure, context=self.context,
                                   all_detectors=bool(value('characterisation').value))
        self._group = ReentrantCallbackGroup()
        self._executor: Executor | None = None
        sections = self.structure.all_section_ids
        self._pr_sections = self.structure.section_ids
        self._mesh_sections = tuple(s for s in self._pr_sections if s != PSI)
        self._screen = self.structure.screen_section_ids
        self._set_power = {s: self.create_client(SetPower, names.set_power(s),
                                                 callback_group=self._group)
                           for s in sections}
        self._set_target = {s: self.create_client(SetTarget, names.set_target(s),
                                                  callback_group=self._group)
                            for s in sections}
        self._change_state = {s: self.create_client(
            ChangeState, f'{names.section_node(s)}/change_state', callback_group=self._group)
            for s in sections}
        self._get_state = {s: self.create_client(
            GetState, f'{names.section_node(s)}/get_state', callback_group=self._group)
            for s in sections}
        self._set_input = self.create_client(SetInputVector, names.SET_INPUT_VECTOR,
                                             callback_group=self._group)
        self._set_laser = self.create_client(SetBool, names.SET_LASER,
                                             callback_group=self._group)
        self._chip_parameters = self.create_client(SetParameters, names.CHIP_PARAMETERS,
                                                   callback_group=self._group)
        self.programmed: Programmed | None = None
        self.passive: PassiveModel | None = None
        self._planned_on: PassiveModel | None = None   # the model the last plan used
        self._passive_pub = self.create_publisher(PassiveModelMsg, '~/passive_model',
                                                  qos.LATCHED)
        self._targets: dict[str, tuple[float, int]] = {}
        # Readings are taken only past this sample: the last one a change was seen in.
        self._changed_at = -1
        self._latest_goal: Any = None     # the goal accepted last
        self._stop_requested: set[int] = set()
        self._busy = ''                   # what holds the mesh now ('' = nothing)
        self._busy_lock = threading.Lock()
        self._action = ActionServer(
            self, ProgramMesh, '~/program', execute_callback=self._execute_program,
            cancel_callback=lambda _: CancelResponse.ACCEPT,
            handle_accepted_callback=self._on_accepted, callback_group=self._group)
        self.create_service(MatrixVectorProduct, '~/multiply', self._on_multiply,
                            callback_group=self._group)
        self.create_service(Trigger, '~/calibrate_receivers', self._on_calibrate,
                            callback_group=self._group)
        self.create_service(Verify, '~/verify', self._on_verify, callback_group=self._group)
        self.create_service(Characterise, '~/characterise', self._on_characterise,
                            callback_group=self._group)
        self.get_logger().info(
            f'orchestrator for the {self.chip_kind} chip ({self.n_modes} modes, '
            f'{len(sections)} sections): action {self.get_fully_qualified_name()}/program, '
            f'services multiply, calibrate_receivers, verify and characterise')

    def attach(self, executor: Executor) -> None:
        """Use ``executor`` (the one spinning this node) to resolve and wake futures."""
        self._executor = executor
        self.monitor.set_waker(executor.wake)

    def _claim(self, task: str) -> bool:
        """Take the mesh for ``task`` unless something holds it (callbacks run on threads)."""
        with self._busy_lock:
            if self._busy:
                return False
            self._busy = task
            return True

    def _param(self, name: str) -> Any:
        return self.get_parameter(name).value

    # Waiting -------------------------------------------------------------
    def _deadline_future(self, inner: Future, timeout_s: float, what: str) -> Future:
        """Future of ``inner``'s result, or TimeoutError after ``timeout_s`` (wall clock)."""
        outer = Future(executor=self._executor)
        timers: list[Any] = []
        # The timer and inner's callback run on the executor's threads: without the
        # lock both could finish outer, and the second exception would never be read.
        lock = threading.Lock()

        def finish(result: Any = None, error: BaseException | None = None) -> None:
            with lock:
                if outer.done():
                    return
                for timer in timers:
                    timer.cancel()
                    self.destroy_timer(timer)
                timers.clear()
                if error is not None:
                    outer.set_exception(error)
                else:
                    outer.set_result(result)

        def on_inner(done: Future) -> None:
            if done.cancelled():
                finish(error=OrchestratorError(f'{what}: cancelled'))
            elif done.exception() is not None:
                finish(error=done.exception())
            else:
                finish(done.result())
        timers.append(self.create_timer(timeout_s, lambda: finish(error=TimeoutError(
            f'{what}: no answer within {timeout_s:g} s')), callback_group=self._group))
        inner.add_done_callback(on_inner)
        return outer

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
                return await self._deadline_future(future, min(WAIT_SLICE_S, remaining), what)
            except TimeoutError:
                if on_slice is not None:
                    on_slice()

    async def _until(self, predicate: Callable[[], bool], timeout_s: float, what: str,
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
        timeout = float(self._param('service_timeout_s'))
        await self._until(client.service_is_ready, timeout,
                          f'{what}: service {client.srv_name} not available')
        attempts = CALL_ATTEMPTS if retry else 1
        for _ in range(attempts - 1):
            future = client.call_async(request)
            try:
                return await self._deadline_future(future, timeout / attempts, what)
            except TimeoutError:
                client.remove_pending_request(future)
                self.get_logger().warning(f'{what}: no answer yet, sending it again')
        try:
            return await self._deadline_future(client.call_async(request), timeout / attempts,
                                               what)
        except TimeoutError:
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
        outcomes = [await task for task in tasks]
        for ok, value in outcomes:
            if not ok:
                raise value
        return [value for _, value in outcomes]

    def _check_goal(self, goal: Any) -> None:
        if goal is None:
            return
        if goal.is_cancel_requested:
            raise _Stopped('cancelled')
        if id(goal) in self._stop_requested:
            raise _Stopped('preempted by a new goal')

    # Graph operations ------------------------------------------------------
    async def _set_targets(self, targets: dict[str, tuple[float, int]]) -> None:
        futures = []
        for section_id, (pr, slope) in targets.items():
            futures.append(self._call(self._set_target[section_id],
                                      SetTarget.Request(target_pr=float(pr), slope=int(slope)),
                                      f'set_target of {section_id}'))
        for section_id, response in zip(targets, await self._gather(futures)):
            if not response.success:
                raise OrchestratorError(f'{section_id} refused its target: {response.message}')
        self._targets.update(targets)

    async def _hold_at(self, powers: dict[str, float]) -> int:
        """Open these sections' loops and hold each at a heater power (W).

        Returns the first sample every one of them reported at its power.
        """
        await self._set_active(tuple(powers), False)
        return await self._set_powers(powers)

    async def _set_powers(self, powers: dict[str, float]) -> int:
        """Set held sections' heater powers (W); the first sample all report them."""
        sections = tuple(powers)
        futures = [self._call(self._set_power[s], SetPower.Request(power_w=float(w)),
                              f'set_power of {s}') for s, w in powers.items()]
        for section_id, response in zip(sections, await self._gather(futures)):
            if not response.success:
                raise OrchestratorError(f'{section_id} refused power {powers[section_id]}: '
                                        f'{response.message}')
        states = self.monitor.states
        await self._until(lambda: all(states[s].heater_power_w == powers[s] for s in sections),
                          float(self._param('service_timeout_s')),
                          f'waiting for {", ".join(sections)} to report their powers')
        return self._changed(max(int(states[s].sample) for s in sections))

    def _changed(self, sample: int) -> int:
        """Note that readings from ``sample`` on show the latest change; returns it.

        The monitor's photocurrents can lag the sections' states, so the
        latest reading it has may predate what a state already reported.
        """
        self._changed_at = max(self._changed_at, sample)
        return sample

    async def _set_active(self, sections: tuple[str, ...], active: bool) -> None:
        verb = 'activate' if active else 'deactivate'
        transition = Transition.TRANSITION_ACTIVATE if active else Transition.TRANSITION_DEACTIVATE
        wanted = State.PRIMARY_STATE_ACTIVE if active else State.PRIMARY_STATE_INACTIVE
        # Ask each node its lifecycle state: the last SectionState lags a transition.
        current = await self._gather([self._call(self._get_state[s], GetState.Request(),
                                                 f'lifecycle state of {s}') for s in sections])
        todo = [s for s, r in zip(sections, current) if r.current_state.id != wanted]
        futures = [self._call(self._change_state[s],
                              ChangeState.Request(transition=Transition(id=transition)),
                              f'{verb} {s}', retry=False) for s in todo]
        for section_id, response in zip(todo, await self._gather(futures)):
            if not response.success:
                raise OrchestratorError(f'{section_id} did not {verb}')
        await self._until(lambda: all(s in self.monitor.states and
                                      bool(self.monitor.states[s].active) == active
                                      for s in sections),
                          float(self._param('service_timeout_s')),
                          'waiting for the sections to report the lifecycle change')

    async def _set_input_vector(self, vector: np.ndarray) -> tuple[np.ndarray, int]:
        """Apply an input; returns it as applied and the first sample read with it."""
        if self.structure.input_stage == 'generator':
            pr, slope = generator_setting(vector)
            await self._set_targets({PSI: (pr, slope)})
            settled = await self._wait_settled((PSI,), float(self._param('lock_timeout_s')),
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
            target = self._targets.get(s)
            if target is not None and (abs(state.target_pr - target[0]) > 1e-12
                                       or state.slope != target[1]):
                return False
            if not (state.locked or state.saturated):
                return False
        return True

    async def _wait_settled(self, sections: tuple[str, ...], timeout_s: float, what: str,
                            goal: Any = None, on_slice: Callable[[], None] | None = None,
                            after: int | None = None) -> int:
        """Wait until every section is locked or saturated on a state past ``after``.

        Returns the sample of the last state that made it so.
        """
        after = max(self.monitor.latest_sample, after if after is not None else -1)
        await self._until(lambda: self._settled(sections, after), timeout_s, what, goal,
                          on_slice)
        return self._changed(max(int(self.monitor.states[s].sample) for s in sections))

    async def _samples(self, count: int, laser_on: bool = True, goal: Any = None,
                       after: int | None = None) -> Reading:
        """Mean reading of ``count`` samples past ``after``, the latest seen and the last change.

        The monitor can lag the chip; a change the chip reports the sample of
        passes that sample as ``after``.
        """
        start = max(self.monitor.latest_sample, self._changed_at,
                    -1 if after is None else after)
        collection = self.monitor.collect(count, start, self._executor, laser_on)
        # A limit, not an estimate: a 16 x 16 graph steps a few samples per second.
        timeout = float(self._param('lock_timeout_s'))
        try:
            return await self._await_in_slices(collection, timeout,
                                               f'collecting {count} samples', goal)
        finally:
            collection.cancel()

    async def _ensure_dark(self) -> None:
        needed = int(self._param('dark_samples'))
        if self.monitor.dark_count >= needed:
            return
        await self._call(self._set_laser, SetBool.Request(data=False), 'laser off')
        try:
            await self._samples(needed, laser_on=False)
        finally:
            await self._call(self._set_laser, SetBool.Request(data=True), 'laser on')
        await self._samples(1, laser_on=True)

    async def _set_laser_for(self, plan: ProgrammingPlan) -> None:
        """Raise the laser until the plan's brightest waveguide is at the detectors' linear top.

        Mesh chips only (the core's ``set_laser_for_plan``); the chip applies it
        from its next sample, and readings past the change count only.
        """
        linear = float(self._param('detector_linear_max_w'))
        if self.structure.input_stage != 'modulators' or linear <= 0:
            return
        watts = min(float(self._param('max_laser_power_w')), linear / plan.brightest_fraction)
        request = SetParameters.Request(
            parameters=[Parameter('laser_power_w', value=watts).to_parameter_msg()])
        response = await self._call(self._chip_parameters, request, 'laser power')
        result = response.results[0]
        if not result.successful:
            raise OrchestratorError(f'the chip refused laser power {watts} W: {result.reason}')
        self._changed(self.monitor.latest_sample + 1)

    def _measure(self, reading: Reading) -> tuple[np.ndarray, np.ndarray]:
        return measure(reading.outputs_a, reading.receivers_a, *self.monitor.dark())

    # Planning ------------------------------------------------------------
    def validate_goal(self, goal: Any) -> tuple[np.ndarray, str]:
        """Check a programming goal; returns the matrix and topology or raises ValueError."""
        n = int(goal.n_modes)
        if n != self.n_modes:
            raise ValueError(f'n_modes is {n}, the chip has {self.n_modes} modes '
                             f'({self.chip_kind} chip)')
        topology = goal.topology or self.structure.layout.topology
        if topology not in ('clements', 'reck'):
            raise ValueError(f'unknown topology {topology!r}: allowed are clements, reck')
        if topology != self.structure.layout.topology:
            raise ValueError(f'the chip is a {self.structure.layout.topology} mesh; it cannot '
                             f'implement a {topology} decomposition')
        real, imag = np.asarray(goal.unitary_real, float), np.asarray(goal.unitary_imag, float)
        if real.size != n * n or imag.size != n * n:
            raise ValueError(f'unitary_real and unitary_imag need {n * n} values each '
                             f'(row-major {n} x {n}), got {real.size} and {imag.size}')
        matrix = (real + 1j * imag).reshape(n, n)
        return check_unitary(matrix, atol=1e-6, name='target matrix'), topology

    def plan(self, unitary: np.ndarray, topology: str) -> tuple[MeshPhases, ProgrammingPlan]:
        """Decompose and plan every section's target for the calibration vector.

        After a bring-up (``characterise``) the phases are fitted to the
        measured mesh and the targets are what its detectors read there.
        """
        if self.structure.input_stage == 'generator':
            phases = decompose(unitary, topology)
            return phases, plan_targets(phases, generator_vector(*PAPER_CALIBRATION))
        rng = np.random.default_rng(int(self._param('seed')))
        passive = self.passive if topology == self.structure.layout.topology else None
        self._planned_on = passive
        if passive is None:
            phases = decompose(unitary, topology)
            return phases, plan_targets(phases, choose_calibration_vector(phases, rng).vector)
        phases = fit_phases(unitary, passive, topology).phases
        vector = choose_calibration_vector(phases, rng).vector
        return phases, plan_device_targets(phases, passive, vector)

    def _input_targets(self, plan: ProgrammingPlan) -> dict[str, tuple[float, int]]:
        targets = {t.section_id: (t.target_pr, t.slope) for t in plan.targets}
        if self.structure.input_stage == 'generator':
            targets[PSI] = PAPER_CALIBRATION
        return targets

    def _worst_error(self) -> float:
        errors = [abs(self.monitor.states[s].measured_pr - self._targets[s][0])
                  for s in self._targets if s in self.monitor.states]
        return float(max(errors)) if errors else float('nan')

    def _locked_count(self) -> int:
        return sum(1 for s in self.structure.section_ids
                   if s in self.monitor.states and self.monitor.states[s].locked)

    async def _lock(self, plan: ProgrammingPlan, timeout_s: float, goal: Any = None,
                    on_slice: Callable[[], None] | None = None,
                    screen: dict[str, tuple[float, int]] | None = None) -> int:
        """Apply the calibration vector and every target, activate, wait for the lock.

        The screen's loops run too when ``screen`` gives their targets.
        """
        sections = self._pr_sections + (tuple(screen) if screen else ())
        await self._set_active(sections, True)
        first = -1
        if self.structure.input_stage == 'modulators':
            _, first = await self._set_input_vector(plan.calibration_vector)
        await self._set_targets({**self._input_targets(plan), **(screen or {})})
        return await self._wait_settled(sections, timeout_s, 'locking the mesh', goal,
                                        on_slice, after=first)

    async def _calibrate_receivers(self, phases: MeshPhases, plan: ProgrammingPlan,
                                   goal: Any = None) -> tuple[np.ndarray, int]:
        """Receiver offsets from a state of known ``chi`` (module docstring); last sample."""
        if not self.structure.receiver_ids:
            return np.zeros(0), self.monitor.latest_sample
        timeout = float(self._param('lock_timeout_s'))
        paper = self.structure.input_stage == 'generator'
        if paper:
            # Supplement 1: [1, 0] in, theta at PR(C) = 1/2 (theta = pi/2), chi_C = 0.
            theta = 'mzi_c0_r0_theta'
            # Where psi makes the calibration vector: the climb to PR(A) = 1 may end a
            # period away, and psi's crosstalk onto the gate grows with its power.
            psi_power = float(self.monitor.states[PSI].heater_power_w)
            await self._set_active(('mzi_c0_r0_phi',), False)
            await self._set_targets({PSI: (1.0, 1), theta: (0.5, 1)})
            await self._wait_settled((PSI, theta), timeout, 'Supplement 1 state', goal)
            known_phases = MeshPhases(phases.layout, np.array([np.pi / 2]),
                                      phases.phi.copy(), np.zeros(2))
            known = known_receiver_chi(known_phases, [1.0, 0.0])
        else:
            # The screen off (the output reference) moves the mesh by crosstalk: it settles.
            off = await self._hold_at({s: 0.0 for s in self._screen})
            await self._wait_settled(self._pr_sections, timeout, 'mesh with the screen off',
                                     goal, after=off)
            known = known_receiver_chi(phases, plan.calibration_vector, self._planned_on)
        chi, sample = await self._receiver_phases(int(self._param('calibration_samples')), goal)
        if paper:
            await self._hold_at({PSI: psi_power})
            await self._lock(plan, timeout, goal)
        return receiver_offsets(chi[None, :], known), sample

    async def _receiver_phases(self, samples: int, goal: Any = None) -> tuple[np.ndarray, int]:
        """Mean receiver phases (Eq. 4, offsets kept) after settling, and the last sample."""
        await self._samples(int(self._param('settle_samples')), goal=goal)
        reading = await self._samples(samples, goal=goal)
        return self._measure(reading)[1], reading.last_sample

    async def _lock_screen(self, unitary: np.ndarray, plan: ProgrammingPlan,
                           offsets: np.ndarray, goal: Any = None
                           ) -> tuple[dict[str, tuple[float, int]], np.ndarray]:
        """Lock the screen so the receivers read ``chi(U x_cal)``; returns targets and chi.

        The loops lock the receivers' g+ / (g+ + g-) ratio, which receiver
        imbalance bends slightly against Eq. 4's atan2; one pass moves the
        wanted phase by the residual Eq. 4 reports.
        """
        timeout = float(self._param('lock_timeout_s'))
        output = unitary @ plan.calibration_vector
        goal_chi = relative_phases(output)
        amplitudes = receiver_amplitudes(np.abs(output) ** 2)
        average = int(self._param('average_samples'))
        wanted = goal_chi + offsets
        targets = dict(zip(self._screen, screen_setpoints(wanted, amplitudes)))
        await self._lock(plan, timeout, goal, screen=targets)
        chi, _ = await self._receiver_phases(average, goal)
        # The correction pass: only the screen's targets change.
        wanted = wanted + wrap_phase(goal_chi + offsets - chi)
        targets = dict(zip(self._screen, screen_setpoints(wanted, amplitudes)))
        await self._set_targets(targets)
        await self._wait_settled(self._pr_sections + self._screen, timeout,
                                 'locking the output screen', goal)
        chi, _ = await self._receiver_phases(average, goal)
        return targets, chi - offsets

    def _estimate_unitary(self, plan: ProgrammingPlan) -> np.ndarray:
        """Estimate the mesh (no screen) from the sections' measured PRs."""
        prs = {s: self.monitor.pr_mean(s) for s in self._mesh_sections}
        slopes = {t.section_id: t.slope for t in plan.targets}
        return estimated_unitary(self.structure.layout, plan.calibration_vector, prs, slopes)

    async def _verify(self, unitary: np.ndarray, probes: int, average: int,
                      goal: Any = None) -> tuple[Verification, int, int]:
        """Measure the realised matrix with probe inputs (loops held); first and last sample.

        Leaves the loops held and the last probe applied: the caller re-locks.
        """
        if self.structure.input_stage != 'modulators':
            raise OrchestratorError('verify needs a chip with input modulators (a mesh chip); '
                                    'the paper chip makes its input with the psi loop')
        rng = np.random.default_rng(int(self._param('seed')))
        vectors = probe_vectors(self.n_modes, rng, probes or None)
        await self._set_active(self._mesh_sections + self._screen, False)
        dark_outputs, dark_receivers = self.monitor.dark()
        applied, outputs, receivers = [], [], []
        first = last = -1
        for vector in vectors.T:
            inputs, changed = await self._set_input_vector(vector)
            # Only the input changed: one sample past it is already settled.
            reading = await self._samples(average, goal=goal, after=changed)
            first = reading.first_sample if first < 0 else first
            last = reading.last_sample
            applied.append(inputs)
            outputs.append(reading.outputs_a - dark_outputs)
            receivers.append(reading.receivers_a - dark_receivers)
        # Readings are (4, n_receivers) per probe; reconstruct wants (n_rx, 4, K).
        measured = reconstruct(np.array(applied).T, np.array(outputs).T,
                               np.array(receivers).transpose(2, 1, 0))
        return compare(unitary, measured, len(applied)), first, last

    async def _characterise(self, passes: int, points: int, samples: int
                            ) -> tuple[Characterisation, int, int]:
        """Run the bring-up procedure through the graph; the model and its first and last sample.

        Every section holds (the screen's too); each step sets the powers that
        changed, waits until the sections report them, skips one sample, and
        averages ``samples`` readings of every detector, dark subtracted.
        """
        if self.structure.input_stage != 'modulators':
            raise OrchestratorError('characterise needs a chip with input modulators (a mesh '
                                    'chip)')
        if not self._param('characterisation'):
            raise OrchestratorError('the orchestrator reads only the output detectors: start '
                                    'it with the parameter characterisation: true')
        await self._ensure_dark()
        dark = self.monitor.dark_all()
        sections = self._mesh_sections + self._screen
        await self._set_active(sections, False)
        rng = np.random.default_rng(int(self._param('seed')))
        procedure = Characteriser(self.structure, float(self._param('power_per_2pi_w')),
                                  float(self._param('heater_p_max_w')), rng,
                                  points).procedure(passes)
        held: dict[str, float] = {}
        answer: np.ndarray | None = None
        first = last = -1
        while True:
            try:
                step = procedure.send(answer)
            except StopIteration as done:
                found: Characterisation = done.value
                break
            if isinstance(step, SetInput):
                await self._set_input_vector(step.vector)
                answer = None
                continue
            wanted = {h: float(w) for h, w in zip(self.structure.heater_ids, step.powers_w)
                      if h in sections}
            changed = {h: w for h, w in wanted.items() if held.get(h) != w}
            after = await self._set_powers(changed) if changed else self.monitor.latest_sample
            held.update(changed)
            reading = await self._samples(samples, after=after + 1)
            first = reading.first_sample if first < 0 else first
            last = reading.last_sample
            answer = reading.detectors_a - dark
        return found, first, last

    def _publish_passive(self, model: PassiveModel, first: int, last: int) -> None:
        message = PassiveModelMsg(site_ids=[s.name for s in model.layout.sites],
                                  first_sample=first, last_sample=last)
        message.header.stamp = self.get_clock().now().to_msg()
        message.coupler_errors_rad = [float(v) for v in model.coupler_errors.ravel()]
        message.arm_transmission = [float(v) for v in model.arm_transmission.ravel()]
        message.detector_gain = [float(v) for v in model.detector_gain.ravel()]
        self._passive_pub.publish(message)

    async def _on_characterise(self, request: Characterise.Request,
                               response: Characterise.Response) -> Characterise.Response:
        if not self._claim('characterising the mesh'):
            response.success = False
            response.message = f'busy {self._busy}; try again when it is done'
            return response
        try:
            found, first, last = await self._characterise(
                int(request.passes) or 3, int(request.points) or 25,
                int(request.samples) or 4)
        except (OrchestratorError, TimeoutError, ValueError) as error:
            response.success = False
            response.message = str(error)
            self.get_logger().warning(f'characterise refused: {error}')
            return response
        finally:
            self._busy = ''
        self.passive = found.model
        self.programmed = None
        self._publish_passive(found.model, first, last)
        errors = found.model.coupler_errors
        response.success = True
        response.samples_used = max(0, last - first + 1)
        response.first_sample, response.last_sample = max(first, 0), max(last, 0)
        response.message = (f'characterised {len(found.model.layout.sites)} MZIs in '
                            f'{response.samples_used} samples: coupler errors '
                            f'{1e3 * np.sqrt(np.mean(errors ** 2)):.1f} mrad rms; later programs '
                            'plan for the measured mesh')
        self.get_logger().info(response.message)
        return response

    # Action --------------------------------------------------------------
    def _on_accepted(self, goal_handle: Any) -> None:
        if self._latest_goal is not None:
            self._stop_requested.add(id(self._latest_goal))
        self._latest_goal = goal_handle
        goal_handle.execute()

    async def _execute_program(self, goal_handle: Any) -> ProgramMesh.Result:
        result = ProgramMesh.Result()
        try:
            unitary, topology = self.validate_goal(goal_handle.request)
            phases, plan = self.plan(unitary, topology)
        except ValueError as error:
            goal_handle.abort()
            result.message = f'bad goal: {error}'
            self.get_logger().warning(result.message)
            return result
        try:
            while not self._claim('programming'):
                await self._until(lambda: not self._busy, 600.0,
                                  'waiting for the running goal or product to end', goal_handle)
        except _Stopped as stop:
            goal_handle.abort()
            result.message = f'{stop} before it started'
            self._stop_requested.discard(id(goal_handle))
            return result
        timeout = float(goal_handle.request.timeout_s) or float(self._param('lock_timeout_s'))
        feedback = ProgramMesh.Feedback(sections_total=len(self.structure.section_ids))

        def publish_feedback() -> None:
            feedback.sections_locked = self._locked_count()
            feedback.worst_pr_error = self._worst_error()
            feedback.sample = max(0, self.monitor.latest_sample)
            goal_handle.publish_feedback(feedback)
        try:
            self.programmed = None
            self._changed_at = -1  # a chip started again counts from 0
            # A large graph's chip starts only once every section and observer is
            # connected, which can take minutes.
            await self._until(lambda: self.monitor.latest_sample >= 0, timeout,
                              'waiting for the chip to publish', goal_handle)
            await self._ensure_dark()
            await self._set_laser_for(plan)
            start = self.monitor.latest_sample
            locked = await self._lock(plan, timeout, goal_handle, publish_feedback)
            publish_feedback()
            samples_to_lock = max(0, locked - start)
            mesh = self._estimate_unitary(plan)
            offsets, calibrated = await self._calibrate_receivers(phases, plan, goal_handle)
            screen: dict[str, tuple[float, int]] = {}
            if self._screen:
                screen, chi = await self._lock_screen(unitary, plan, offsets, goal_handle)
                mesh = with_output_phases(mesh, plan.calibration_vector, chi)
            verified = None
            if self.structure.input_stage == 'modulators':
                verified, _, _ = await self._verify(
                    unitary, int(self._param('verify_probes')),
                    int(self._param('verify_samples')), goal_handle)
                mesh = (with_output_phases(verified.measured, plan.calibration_vector, chi)
                        if screen else verified.measured)
                await self._lock(plan, timeout, goal_handle, screen=screen)
            estimate = fidelity(unitary, mesh), fidelity_free_output_phases(unitary, mesh)
            locked = self.monitor.latest_sample
            self.programmed = Programmed(unitary, phases, plan, offsets, locked, screen,
                                         calibrated)
            goal_handle.succeed()
            result.success = True
            result.samples_to_lock = samples_to_lock
            result.time_to_lock_s = samples_to_lock * self.monitor.sample_period_s
            result.estimated_fidelity, result.estimated_fidelity_free_output_phases = estimate
            if verified is not None:
                result.verify_probes = verified.n_probes
                result.amplitude_rmse = float(np.sqrt(np.mean(verified.amplitude_errors ** 2)))
                result.phase_rmse_rad = float(np.sqrt(np.mean(verified.phase_errors ** 2)))
            result.receiver_ids = list(self.structure.receiver_ids)
            result.receiver_offsets_rad = [float(v) for v in offsets]
            result.calibration_sample = calibrated
            screen_text = (f', then the output screen ({len(screen)} loops)' if screen
                           else '')
            how = (f'measured with {verified.n_probes} probes' if verified is not None
                   else 'estimated from the sections')
            result.message = (f'locked {len(self._pr_sections)} sections in '
                              f'{samples_to_lock} samples{screen_text}; fidelity {how} '
                              f'{estimate[0]:.6f} ({estimate[1]:.6f} with output phases free)')
            self.get_logger().info(result.message)
        except _Stopped as stop:
            await self._hold_all()
            if goal_handle.is_cancel_requested:
                goal_handle.canceled()
            else:
                goal_handle.abort()
            result.message = f'{stop}: every loop holds its command in force'
            self.get_logger().info(result.message)
        except (OrchestratorError, TimeoutError, ValueError) as error:
            goal_handle.abort()
            result.message = str(error)
            self.get_logger().error(f'programming failed: {error}')
        finally:
            self._stop_requested.discard(id(goal_handle))
            if self._latest_goal is goal_handle:
                self._latest_goal = None
            self._busy = ''
        result.calibration_real = [float(v) for v in np.real(plan.calibration_vector)]
        result.calibration_imag = [float(v) for v in np.imag(plan.calibration_vector)]
        result.min_observability = plan.min_observability
        targets = {t.section_id: (t.target_pr, t.slope) for t in plan.targets}
        if self.programmed is not None:
            targets.update(self.programmed.screen_targets)
        result.section_ids = list(targets)
        result.target_prs = [pr for pr, _ in targets.values()]
        result.slopes = [slope for _, slope in targets.values()]
        return result

    async def _hold_all(self) -> None:
        try:
            await self._set_active(self.structure.all_section_ids, False)
        except (OrchestratorError, TimeoutError) as error:
            self.get_logger().error(f'could not hold every loop: {error}')

    # Products ------------------------------------------------------------
    def _check_vector(self, real: Any, imag: Any) -> np.ndarray:
        real, imag = np.asarray(real, float), np.asarray(imag, float)
        if real.size != imag.size:
            raise ValueError(f'input_real has {real.size} values, input_imag {imag.size}')
        if real.size != self.n_modes:
            raise ValueError(f'the input vector has {real.size} values; the chip has '
                             f'{self.n_modes} modes')
        vector = check_vector(real + 1j * imag, self.n_modes, 'input vector')
        if self.structure.input_stage == 'generator':
            generator_setting(vector)
        return vector

    async def multiply(self, vector: np.ndarray, average: int
                       ) -> tuple[ProductResult, Reading]:
        """Run one product on the programmed mesh (loops held, relock when due)."""
        programmed = self.programmed
        assert programmed is not None
        period = float(self._param('relock_period_s'))
        elapsed = (self.monitor.latest_sample - programmed.locked_sample) * \
            self.monitor.sample_period_s
        if period > 0 and elapsed >= period:
            self.get_logger().info(f're-locking with the calibration vector after '
                                   f'{elapsed:.3g} s of chip time')
            programmed.locked_sample = await self._lock(
                programmed.plan, float(self._param('lock_timeout_s')),
                screen=programmed.screen_targets)
        await self._set_active(self._mesh_sections + self._screen, False)
        applied, first = await self._set_input_vector(vector)
        settle = max(1, int(self._param('settle_samples')))
        reading = await self._samples(average, after=first + settle - 1)
        ratios, chi = self._measure(reading)
        result = product_result(programmed.unitary, applied, ratios,
                                chi - programmed.receiver_offsets)
        return result, reading

    async def _on_multiply(self, request: MatrixVectorProduct.Request,
                           response: MatrixVectorProduct.Response
                           ) -> MatrixVectorProduct.Response:
        try:
            vector = self._check_vector(request.input_real, request.input_imag)
            if self.programmed is None:
                raise OrchestratorError('nothing is programmed: send a goal to '
                                        f'{self.get_fully_qualified_name()}/program first')
            if not self._claim('running a product'):
                raise OrchestratorError(f'busy {self._busy}; try again when it is done')
            try:
                average = int(request.average_samples) or int(self._param('average_samples'))
                result, reading = await self.multiply(vector, average)
            finally:
                self._busy = ''
        except (ValueError, OrchestratorError, TimeoutError) as error:
            response.success = False
            response.message = str(error)
            self.get_logger().warning(f'product refused: {error}')
            return response
        response.success = True
        _fill(response, result, reading)
        return response

    async def _on_calibrate(self, request: Trigger.Request, response: Trigger.Response
                            ) -> Trigger.Response:
        programmed = self.programmed
        if programmed is None or not self._claim('calibrating the receivers'):
            response.success = False
            response.message = ('nothing is programmed' if programmed is None
                                else f'busy {self._busy}')
            return response
        try:
            await self._lock(programmed.plan, float(self._param('lock_timeout_s')))
            programmed.receiver_offsets, programmed.calibration_sample = \
                await self._calibrate_receivers(programmed.phases, programmed.plan)
            if self._screen:
                programmed.screen_targets, _ = await self._lock_screen(
                    programmed.unitary, programmed.plan, programmed.receiver_offsets)
            programmed.locked_sample = self.monitor.latest_sample
            response.success = True
            response.message = 'receiver offsets (rad): ' + ', '.join(
                f'{r} {v:+.6f}' for r, v in zip(self.structure.receiver_ids,
                                                programmed.receiver_offsets))
        except (OrchestratorError, TimeoutError, ValueError) as error:
            response.success = False
            response.message = str(error)
        finally:
            self._busy = ''
        return response

    async def _on_verify(self, request: Verify.Request, response: Verify.Response
                         ) -> Verify.Response:
        programmed = self.programmed
        if programmed is None or not self._claim('verifying the mesh'):
            response.success = False
            response.message = ('nothing is programmed: send a goal to '
                                f'{self.get_fully_qualified_name()}/program first'
                                if programmed is None else f'busy {self._busy}; try again '
                                'when it is done')
            return response
        try:
            n = self.n_modes
            if request.probes and request.probes < n + 1:
                raise ValueError(f'probes must be 0 (max(3 N, 24)) or at least {n + 1} for '
                                 f'{n} modes, got {request.probes}')
            average = int(request.average_samples) or int(self._param('verify_samples'))
            verified, first, last = await self._verify(programmed.unitary,
                                                       int(request.probes), average)
            await self._set_input_vector(programmed.plan.calibration_vector)
            chi, _ = await self._receiver_phases(average)
            with_phases = with_output_phases(verified.measured, programmed.plan.calibration_vector,
                                             chi - programmed.receiver_offsets)
            await self._lock(programmed.plan, float(self._param('lock_timeout_s')),
                             screen=programmed.screen_targets)
            programmed.locked_sample = self.monitor.latest_sample
        except (ValueError, OrchestratorError, TimeoutError) as error:
            response.success = False
            response.message = str(error)
            self.get_logger().warning(f'verify refused: {error}')
            return response
        finally:
            self._busy = ''
        response.success = True
        response.probes = verified.n_probes
        response.fidelity = fidelity(programmed.unitary, with_phases)
        response.fidelity_free_output_phases = verified.fidelity
        response.measured_real = [float(v) for v in verified.aligned.real.ravel()]
        response.measured_imag = [float(v) for v in verified.aligned.imag.ravel()]
        response.amplitude_errors = [float(v) for v in verified.amplitude_errors.ravel()]
        response.phase_errors = [float(v) for v in verified.phase_errors.ravel()]
        response.first_sample, response.last_sample = int(first), int(last)
        response.message = (f'measured with {verified.n_probes} probes: fidelity '
                            f'{response.fidelity:.6f} ({verified.fidelity:.6f} with output phases '
                            f'free), amplitude rms error '
                            f'{np.sqrt(np.mean(verified.amplitude_errors ** 2)):.2e}, phase rms '
                            f'{np.sqrt(np.mean(verified.phase_errors ** 2)):.2e} rad')
        return response


def _fill(response: MatrixVectorProduct.Response, result: ProductResult,
          reading: Reading) -> None:
    def split(values: np.ndarray) -> tuple[list[float], list[float]]:
        return [float(v) for v in np.real(values)], [float(v) for v in np.imag(values)]
    response.applied_real, response.applied_imag = split(result.applied)
    response.expected_real, response.expected_imag = split(result.expected)
    response.measured_real, response.measured_imag = split(result.measured)
    response.measured_power_ratios = [float(v) for v in result.measured_ratios]
    response.expected_power_ratios = [float(v) for v in result.expected_ratios]
    response.measured_relative_phases = [float(v) for v in result.measured_chi]
    response.expected_relative_phases = [float(v) for v in result.expected_chi]
    response.power_errors = [float(v) for v in result.errors.power_errors]
    response.phase_errors = [float(v) for v in result.errors.phase_errors]
    response.first_sample = int(reading.first_sample)
    response.last_sample = int(reading.last_sample)
