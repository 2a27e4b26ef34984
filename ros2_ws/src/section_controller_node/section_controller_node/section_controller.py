r"""Lifecycle node closing the feedback loop of one actuator-coupler-sensor section.

One node per section, named after the section (``mzi_c0_r0_phi``) in the
namespace ``/mesh``, so its private names ``~/heater_command``, ``~/state``,
``~/config`` and ``~/set_target`` are the ones ``photonic_ros.names`` gives.
The loop math is the core's: ``ScalarSection`` and ``scalar_reading`` on
a local wiring of the detectors this section reads; the node only moves
numbers between topics and the core (STYLE.md 2).

Lifecycle (STYLE.md 7, DESIGN.md): *unconfigured* nodes neither subscribe
nor answer; ``configure`` finds the section's detectors in the chip's
photocurrents, subscribes to ``/chip/photocurrents`` and creates the
publishers and the ``~/set_target`` and ``~/set_power`` services; *inactive*
nodes answer every lockstep sample with the held heater command (the
paper's "control off"; ``~/set_power`` changes it), so holding never stalls
the chip; *active* nodes close the loop, the
integrator seeded from the command in force so nothing jumps.

Per sample ``k``: the chip's reading of ``k`` comes in one message; the
``loop.SectionLoop`` measures it and steps the loop, and a ``HeaterCommand``
with ``V = sqrt(P R_nominal)`` answers sample ``k``.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable, Optional

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from photonic_interfaces.msg import HeaterCommand, Photocurrents, SectionConfig, SectionState
from photonic_interfaces.srv import SetPower, SetTarget
from photonic_ros import names, qos, runner
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter

from .lifecycle import guard_change_state_service
from .loop import make_section, PowerSchedule, SectionLoop
from .parameters import CONTROL_PARAMETERS, parameter_table, STRUCTURAL_PARAMETERS, \
    validation_error
from .startup import after_chip_voltage, after_observers
from .wiring import local_wiring

DEFAULT_NODE_NAME = 'section_controller'
DIAGNOSTICS_PERIOD_S = 1.0


class SectionController(LifecycleNode):
    """One section's feedback loop: photocurrents in, a heater command per sample out."""

    def __init__(self, node_name: str = DEFAULT_NODE_NAME, *,
                 namespace: str = names.MESH_NAMESPACE, **kwargs: Any) -> None:
        super().__init__(node_name, namespace=namespace, **kwargs)
        guard_change_state_service(self)
        self._parameter_names: list[str] = []
        try:
            for name, default, parameter_descriptor in parameter_table(self.get_name()):
                self.declare_parameter(name, default, parameter_descriptor)
                self._parameter_names.append(name)
            reason = validation_error(self._values())
            if reason is not None:
                raise ValueError(f'{self.get_fully_qualified_name()}: invalid parameters: '
                                 f'{reason}')
        except BaseException:
            self.destroy_node()
            raise
        self.section_id: str = self.get_parameter('section_id').value
        # The heater power this node last commanded (None: never): survives cleanup,
        # since the chip keeps applying it.
        self._commanded_power: Optional[float] = None
        self._sample_stamp: Optional[Time] = None
        self._active = False
        self._entities: list[tuple[Callable[[Any], Any], Any]] = []
        self._loop: Optional[SectionLoop] = None
        self._reset_counters()
        self._cache_per_sample_parameters()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.get_logger().info(f'section controller for {self.section_id} created (unconfigured)')
        if self.get_parameter('autostart').value:
            self._autostart()

    # --- parameters ------------------------------------------------------------------

    def _values(self) -> dict[str, Any]:
        return {name: self.get_parameter(name).value for name in self._parameter_names}

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Validate a change against the other values; apply happens after (post-set)."""
        values = self._values()
        changes = {p.name: p.value for p in parameters if p.name in values}
        values.update(changes)
        if self._loop is not None:
            for name in STRUCTURAL_PARAMETERS:
                if name in changes and changes[name] != self.get_parameter(name).value:
                    return SetParametersResult(
                        successful=False,
                        reason=f'{name} describes the chip and is read when configuring: '
                               'clean the node up (unconfigured) before changing it')
        reason = validation_error(values)
        return SetParametersResult(successful=reason is None, reason=reason or '')

    def _cache_per_sample_parameters(self) -> None:
        # Read every sample: get_parameter's cost is a tenth of a callback's.
        self._per_sample = tuple(self.get_parameter(name).value for name in
                                 ('nominal_dt_s', 'heater_resistance_ohm', 'state_every'))

    def _on_parameters_set(self, parameters: list[Parameter]) -> None:
        """Apply accepted parameters to a configured loop and republish its config."""
        changed = {p.name for p in parameters} & set(self._parameter_names)
        self._cache_per_sample_parameters()
        loop = self._loop
        if loop is None or not changed:
            return
        if changed & set(CONTROL_PARAMETERS):
            loop.section = make_section(self._values(), loop.power_w, self._active)
        elif changed & {'target_pr', 'slope'}:
            target = (self.get_parameter('target_pr').value, self.get_parameter('slope').value)
            # The same target again changes nothing (a locked loop stays locked), so the
            # SectionStates of a bag say every target change a replay must make.
            if (loop.target_pr, loop.slope) != target:
                loop.section.set_target(*target)
        if 'initial_power_w' in changed and self._commanded_power is None:
            loop.section.power = float(self.get_parameter('initial_power_w').value)
        self.get_logger().info('parameters set: ' + ', '.join(
            f'{p.name}={p.value!r}' for p in parameters if p.name in changed))
        self._publish_config()

    # --- lifecycle --------------------------------------------------------------------

    @property
    def lifecycle_state(self) -> str:
        """Label of the current lifecycle state, e.g. ``inactive``."""
        return self._state_machine.current_state[1]

    @property
    def active(self) -> bool:
        """True while the loop is closed."""
        return self._active

    def _autostart(self) -> None:
        self.get_logger().info('autostart: configuring and activating')
        try:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                self.get_logger().error('autostart: configure failed, staying unconfigured')
                return
            if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
                self.get_logger().error('autostart: activate failed, staying inactive')
        except _rclpy.RCLError as error:
            self.get_logger().error(f'autostart: transition rejected: {error}')

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Find the section's detectors, create subscriptions, publishers and services."""
        self.get_logger().info(f'configuring {self.section_id} (from {state.label})')
        values = self._values()
        try:
            wiring = local_wiring(values['chip'], values['n_modes'], values['topology'],
                                  self.section_id)
        except ValueError as error:
            self.get_logger().error(f'configure failed: {error}')
            return TransitionCallbackReturn.FAILURE
        held = (self._commanded_power if self._commanded_power is not None
                else values['initial_power_w'])
        self._active = False
        self._loop = SectionLoop(wiring, make_section(values, held, False), self.get_logger())
        self._reset_counters()
        self._check_names()
        self._command_pub = self.create_publisher(HeaterCommand, '~/heater_command',
                                                  qos.LOCKSTEP_PUB)
        self._command = HeaterCommand(section_id=self.section_id, heater_id=wiring.heater_id)
        # States kept as long as a command for a reader's repair. Volatile:
        # offered transient local, the 255 states of a 16x16 mesh slowed the whole graph
        # by a third (README, 16x16 runs); wait_for_observers covers the start instead.
        self._state_pub = self.create_publisher(SectionState, '~/state', qos.LOCKSTEP)
        self._config_pub = self.create_publisher(SectionConfig, '~/config', qos.LATCHED)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS,
                                                      qos.TELEMETRY_PUB)
        self._entities = [(self.destroy_publisher, publisher) for publisher in (
            self._command_pub, self._state_pub, self._config_pub, self._diagnostics_pub)]
        observers, timeout = values['wait_for_observers'], values['startup_timeout_s']
        waiting = observers > self._state_pub.get_subscription_count()

        def read() -> None:
            if waiting:
                self._entities += after_observers(self, self._state_pub, observers, timeout,
                                                  self._read_chip)
            else:
                self._read_chip()
        # A fresh process after a crash: the chip still holds the old command.
        resuming = values['resume_from_chip'] and self._commanded_power is None
        if resuming:
            self._entities += after_chip_voltage(
                self, wiring.heater_id, timeout, lambda volts: (self._resume(volts), read()))
        else:
            read()
        for service_type, name, callback in (
                (SetTarget, '~/set_target', self._on_set_target),
                (SetPower, '~/set_power', self._on_set_power)):
            service = self.create_service(service_type, name, callback)
            self._entities.append((self.destroy_service, service))
        timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics,
                                  clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._entities.append((self.destroy_timer, timer))
        self._publish_config()
        tau, latency = values['heater_time_constant_s'], values['command_latency_samples']
        # SectionConfig has no fields for the lag model: the log says it.
        lag = (f'; heater lag model: tau {tau:g} s, latency {latency} samples' if tau or latency
               else '')
        self.get_logger().info(
            f'configured: {wiring.kind} section, heater {wiring.heater_id}, sensor '
            f'{wiring.sensor_detector}, reading {", ".join(wiring.input_topics)}'
            f'{f" once ~/state has {observers} subscribers" if waiting else ""}'
            f'{" after the chip says what it holds" if resuming else ""}; holding '
            f'{held:.6g} W{lag}')
        return TransitionCallbackReturn.SUCCESS

    def _read_chip(self) -> None:
        """Subscribe to the chip's photocurrents."""
        subscription = self.create_subscription(Photocurrents, names.PHOTOCURRENTS,
                                                self._on_photocurrents, qos.LOCKSTEP)
        self._entities.append((self.destroy_subscription, subscription))

    def _resume(self, volts: Optional[float]) -> None:
        """Hold the power of the voltage the chip applies (after_chip_voltage)."""
        if volts is None or self._loop is None:
            return
        values = self._values()
        power = min(volts ** 2 / values['heater_resistance_ohm'], values['p_max_w'])
        self._loop.section = make_section(values, power, self._active)
        self.get_logger().info(f'resuming from {power:.6g} W ({volts:.6g} V), what the chip '
                               f'holds on {self._loop.wiring.heater_id}')

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Seed the integrator from the command in force and close the loop."""
        held = self._held_power()
        # A fresh start of the loop from the held power: the core sums the phase
        # steps of inactive sections into its unreachable-target sweep, which
        # must not carry over into the closed loop. Lock counting restarts.
        self._loop.section = make_section(self._values(), held, True)
        self._active = True
        self.get_logger().info(f'activated (from {state.label}): loop closed from {held:.6g} W')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Open the loop and hold the command in force."""
        self._active = False
        if self._loop is not None:
            self._loop.section.active = False
        self.get_logger().info(
            f'deactivated (from {state.label}): holding {self._held_power():.6g} W')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Destroy what configure created."""
        self._teardown()
        self.get_logger().info(f'cleaned up (from {state.label})')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Destroy what configure created (from any state)."""
        self._teardown()
        self.get_logger().info(f'shut down (from {state.label})')
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Recover from a failed transition by tearing down to unconfigured."""
        self._teardown()
        self.get_logger().error(f'error in a transition from {state.label}: torn down')
        return TransitionCallbackReturn.SUCCESS

    def _teardown(self) -> None:
        # First: a callback queued before this reads a missing loop and returns.
        self._loop = None
        self._active = False
        for destroy, entity in reversed(self._entities):
            destroy(entity)
        self._entities = []
        self._reset_counters()

    def _reset_counters(self) -> None:
        self._samples_answered = 0
        self._state_key: tuple[Any, ...] = ()
        self._state_at = 0
        self._answered_at_last_diagnostics = 0
        self._diagnostics_wall_s = time.monotonic()

    def _check_names(self) -> None:
        """Warn when the private names differ from what the chip and tools expect."""
        expected = {'~/heater_command': names.heater_command(self.section_id),
                    '~/state': names.section_state(self.section_id),
                    '~/config': names.section_config(self.section_id)}
        for private, wanted in expected.items():
            resolved = self.resolve_topic_name(private)
            if resolved != wanted:
                self.get_logger().warning(
                    f'{private} resolves to {resolved}, not {wanted}: name the node after '
                    f'its section in {names.MESH_NAMESPACE} (__node:={self.section_id} '
                    f'__ns:={names.MESH_NAMESPACE}) or the chip will not hear it')
        resolved = self.resolve_service_name('~/set_target')
        if resolved != names.set_target(self.section_id):
            self.get_logger().warning(
                f'~/set_target resolves to {resolved}, not {names.set_target(self.section_id)}')

    # --- per sample -------------------------------------------------------------------

    def _held_power(self) -> float:
        if self._loop is not None:
            return self._loop.power_w
        if self._commanded_power is not None:
            return self._commanded_power
        return float(self.get_parameter('initial_power_w').value)

    def _on_photocurrents(self, msg: Photocurrents) -> None:
        """Answer a sample's reading with the heater command."""
        loop = self._loop
        if loop is None:   # queued before a cleanup tore the wiring down
            return
        if loop.accepts(msg):
            self._answer(loop, msg)

    def _answer(self, loop: SectionLoop, msg: Photocurrents) -> None:
        """Update the loop with one sample and publish its heater command."""
        nominal_dt_s, resistance_ohm, state_every = self._per_sample
        power = loop.step(msg, nominal_dt_s, self._active)
        sample, stamp = int(msg.sample), msg.header.stamp
        voltage = math.sqrt(max(power, 0.0) * resistance_ohm)
        command = self._command   # refilled: publish copies it
        command.sample, command.voltage_v, command.power_w = sample, voltage, power
        command.active = self._active
        command.header.stamp = stamp
        self._sample_stamp = stamp
        self._publish(self._command_pub, command)
        self._commanded_power = power
        self._samples_answered += 1
        # A state on every change, so a bag holds each target change and lock at its
        # sample (replay needs them); in between, one per state_every samples.
        key = (self._state_machine.current_state[0], self._active, loop.target_pr, loop.slope,
               loop.locked, loop.settled, None if self._active else power)
        if key != self._state_key or self._samples_answered - self._state_at >= state_every:
            self._state_key, self._state_at = key, self._samples_answered
            self._publish_state(sample, stamp, power, voltage)

    # --- outputs ----------------------------------------------------------------------

    def _publish(self, publisher: Any, msg: Any) -> None:
        """Publish, except while shutting down.

        Ctrl-C shuts the context down from rclpy's signal handler while the
        executor may still run a callback of this node; its publish then
        fails, and that must end the process cleanly, not with a traceback.
        """
        try:
            publisher.publish(msg)
        except _rclpy.RCLError:
            if self.context.ok():
                raise

    def _publish_state(self, sample: int, stamp: Time, power: float, voltage: float) -> None:
        loop = self._loop
        msg = SectionState(
            sample=sample, section_id=self.section_id, lifecycle_state=self.lifecycle_state,
            target_pr=loop.target_pr, slope=loop.slope,
            measured_pr=loop.measured_pr, error=loop.measured_pr - loop.target_pr,
            amplitude=loop.amplitude, locked=loop.locked,
            # Out of reach and done climbing: holding the extremum (SectionState.msg).
            saturated=loop.settled and not loop.locked, active=self._active,
            heater_power_w=power,
            heater_voltage_v=voltage, loop_period_s=loop.loop_period_s,
            samples_answered=self._samples_answered)
        msg.header.stamp = stamp
        self._publish(self._state_pub, msg)

    def section_config(self) -> SectionConfig:
        """Return the SectionConfig message of the configured loop (everything it runs with)."""
        values = self._values()
        wiring = self._loop.wiring
        msg = SectionConfig(
            section_id=self.section_id, heater_id=wiring.heater_id, chip=values['chip'],
            n_modes=values['n_modes'], topology=values['topology'],
            target_pr=values['target_pr'], slope=values['slope'], law=values['law'],
            integral_gain=values['integral_gain'], sine_gain=values['sine_gain'],
            locked_sine_gain=values['locked_sine_gain'], tolerance=values['tolerance'],
            lock_samples=values['lock_samples'], lock_average=values['lock_average'],
            power_per_2pi_w=values['power_per_2pi_w'], p_max_w=values['p_max_w'],
            heater_resistance_ohm=values['heater_resistance_ohm'],
            sensor_detector=wiring.sensor_detector,
            total_detectors=list(wiring.total_detectors),
            amplitude_detectors=list(wiring.amplitude_detectors),
            input_topics=list(wiring.input_topics))
        # The time of the samples it answers (no /clock: a subscription per node
        # cost an 8x8 graph 15 % of its speed); before the first, the node's clock.
        msg.header.stamp = self._sample_stamp or self.get_clock().now().to_msg()
        return msg

    def _publish_config(self) -> None:
        self._publish(self._config_pub, self.section_config())

    def _on_set_target(self, request: SetTarget.Request,
                       response: SetTarget.Response) -> SetTarget.Response:
        """Set target_pr and slope together, through the parameters' validation."""
        target, slope = float(request.target_pr), int(request.slope)
        result = self.set_parameters_atomically([Parameter('target_pr', value=target),
                                                 Parameter('slope', value=slope)])
        response.success = result.successful
        response.message = '' if result.successful else result.reason
        if result.successful:
            self.get_logger().info(f'target set to PR {target:.6g}, slope {slope:+d}')
        else:
            self.get_logger().warning(f'set_target({target!r}, {slope!r}) rejected: '
                                      f'{result.reason}')
        return response

    def _on_set_power(self, request: SetPower.Request,
                      response: SetPower.Response) -> SetPower.Response:
        """Hold the heater at a given power, or step through a schedule first; loop open only."""
        loop = self._loop
        response.latest_sample = (loop.latest_sample or 0) if loop is not None else 0
        reason = self._power_request_error(request)
        if reason:
            response.message = reason
            self.get_logger().warning(f'set_power({request.power_w!r}) rejected: {reason}')
            return response
        power, schedule = float(request.power_w), [float(p) for p in request.schedule_w]
        if schedule:
            loop.schedule = PowerSchedule(int(request.start_sample),
                                          int(request.samples_per_point), tuple(schedule), power)
            self.get_logger().debug(
                f'{len(schedule)} powers from sample {request.start_sample}, '
                f'{request.samples_per_point} samples each, then {power:.6g} W (set_power)')
        else:
            loop.schedule = None
            loop.section.power = power
            self.get_logger().info(f'holding {power:.6g} W (set_power)')
        response.success = True
        return response

    def _power_request_error(self, request: SetPower.Request) -> str:
        """Say what is wrong with a set_power request ('' if nothing)."""
        loop = self._loop
        if loop is None:
            return 'the node is not configured'
        if self._active:
            return 'the loop is closed (active): deactivate it before setting a power'
        p_max = float(self.get_parameter('p_max_w').value)
        for name, value in [('power_w', request.power_w)] + [
                (f'schedule_w[{k}]', v) for k, v in enumerate(request.schedule_w)]:
            if not (math.isfinite(value) and 0.0 <= value <= p_max):
                return f'{name} must lie in [0, p_max_w = {p_max:g}] W, got {value!r}'
        if len(request.schedule_w) == 0:
            return ''
        if request.samples_per_point < 1:
            return 'samples_per_point must be >= 1 with a schedule, got 0'
        latest = loop.latest_sample
        if latest is not None and request.start_sample <= latest:
            return (f'start_sample {request.start_sample} has passed: the section has '
                    f'answered sample {latest}; a schedule must start after it')
        return ''

    def _publish_diagnostics(self) -> None:
        """Publish lock state, loop period and answered samples on /diagnostics."""
        loop = self._loop
        if loop is None:
            return
        now = time.monotonic()
        answered = self._samples_answered - self._answered_at_last_diagnostics
        rate = answered / max(now - self._diagnostics_wall_s, 1e-9)
        self._answered_at_last_diagnostics = self._samples_answered
        self._diagnostics_wall_s = now
        locked, saturated = loop.locked, loop.saturated
        status = DiagnosticStatus(name=f'section_controller: {self.section_id}',
                                  hardware_id=self.section_id)
        if answered == 0:
            status.level, status.message = DiagnosticStatus.STALE, 'no samples answered'
        elif not self._active:
            status.level, status.message = DiagnosticStatus.OK, 'holding (loop open)'
        elif saturated:
            status.level, status.message = DiagnosticStatus.WARN, 'target out of reach'
        elif locked:
            status.level, status.message = DiagnosticStatus.OK, 'locked'
        else:
            status.level, status.message = DiagnosticStatus.WARN, 'not locked'
        entries = {
            'lifecycle_state': self.lifecycle_state, 'locked': locked, 'saturated': saturated,
            'target_pr': loop.target_pr, 'measured_pr': loop.measured_pr,
            'heater_power_w': loop.power_w, 'loop_period_s': loop.loop_period_s,
            'samples_answered': self._samples_answered, 'samples_per_wall_s': round(rate, 3),
            'dark_samples': loop.dark_count}
        status.values = [KeyValue(key=key, value=str(value)) for key, value in entries.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._publish(self._diagnostics_pub, msg)


def build_or_exit(build: Callable[[], list[SectionController]],
                  program: str) -> list[SectionController]:
    """Build nodes; exit with the reason (no traceback) when their parameters are invalid."""
    try:
        return build()
    except (ValueError, ParameterException) as error:
        raise SystemExit(f'{program}: {error}') from None


def main(args: Optional[list[str]] = None) -> None:
    """Entry point: one SectionController, named and namespaced by ``--ros-args``."""
    runner.run(lambda: build_or_exit(lambda: [SectionController()], 'section_controller'),
               args)


if __name__ == '__main__':
    main()
