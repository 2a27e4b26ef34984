"""
The simulated photonic chip as a ROS 2 node (DESIGN.md, photonic_chip_node).

A thin wrapper around ``photonic_mesh.chip``: the node holds one seeded
``Chip`` built by ``make_chip``, feeds it the heater commands it receives and
publishes what its detectors read. All topic and service names come from
``photonic_ros.names`` and all QoS profiles from ``photonic_ros.qos``.

Topics:

* out: ``/chip/photocurrents`` (Photocurrents: every detector, one message
  a sample), ``/chip/detectors`` (DetectorLayout, latched: their ids, in
  order), ``/chip/receivers`` (ReceiverReadings), ``/chip/ground_truth``
  (GroundTruth, evaluation only, every ``truth_every`` samples and the last),
  ``/clock`` (lockstep only) and ``/diagnostics`` (about once a wall second);
* in: ``/mesh/<section_id>/heater_command`` (HeaterCommand) for every heater
  that has a section loop, checked by ``commands.CommandCheck`` (future, stale
  and out-of-range commands are refused and counted).

Services (``services.ChipServices``): ``/chip/set_input_vector``,
``inject_disturbance``, ``get_heater_voltages`` and ``set_laser``.

Lockstep protocol (``clock_mode: lockstep``, deterministic): see ``lockstep``,
which keeps its books. The wait never blocks a callback: the command
callback only records the answer and, when the sample is complete, starts a
zero-period one-shot timer whose callback steps; a steady-clock timer of
period ``lockstep_timeout_s``, reset at every publication, fires the timeout.
On Ctrl-C or SIGTERM a lockstep chip stops stepping and, while a recorder
publishes ``/chip/recorded``, stays up (runner.FINISH_LIMIT_S at most) until
the recorder holds every lockstep topic up to the last sample: its last
readings, and the answers to them, are not lost with the process.

Real-time mode (``clock_mode: realtime``): a steady-clock timer at
``sample_rate_hz`` applies the latest commands, steps and publishes, stamped
with the wall clock; no ``/clock``.
"""

from __future__ import annotations

from functools import partial
import time
from typing import Any, Callable, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from photonic_interfaces.msg import (DetectorLayout, GroundTruth, HeaterCommand,
                                     Photocurrents, ReceiverReadings)
from photonic_interfaces.srv import GetHeaterVoltages, InjectDisturbance, SetInputVector
from photonic_mesh.chip import make_chip
from photonic_mesh.structure import ChipStructure, make_structure
from photonic_mesh.profiles import apply_overrides, get_profile, NoiseProfile, parse_overrides
from photonic_ros import names, qos
from photonic_ros.cdr_fields import heater_command_fields
from photonic_ros.runner import run
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.logging import get_logger
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time as RclpyTime
from rosgraph_msgs.msg import Clock as ClockMessage
from std_srvs.srv import SetBool

from .commands import CommandCheck
from .connections import Connections
from .diagnostics import ChipReport
from .disturbances import Disturbances
from .lockstep import Lockstep
from .inputs import input_vector, input_vector_declarations
from .parameters import check_parameter, Declaration, expected_section_ids, list_ids, \
    runtime_declarations, structural_declarations
from .readings import SampleMessages, truth_message
from .services import ChipServices

_STARTUP_POLL_S = 0.05
_STARTUP_REPORT_S = 10.0
_DIAGNOSTICS_PERIOD_S = 1.0
_WARN_THROTTLE_S = 1.0


class ChipNode(ChipServices, Node):
    """The simulated chip: publishes detector readings, applies heater commands."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('chip', **kwargs)
        self._structure: ChipStructure | None = None
        self.add_on_set_parameters_callback(self._validate_parameters)
        self._declare(structural_declarations())
        value = self._value
        self._kind = value('chip')
        self._n_modes = value('n_modes')
        self._topology = value('topology')
        self._structure = structure = make_structure(self._kind, self._n_modes, self._topology)
        self._declare(runtime_declarations())
        self.add_post_set_parameters_callback(self._apply_parameters)

        overrides = parse_overrides(value('profile_overrides') or ())
        self.profile: NoiseProfile = apply_overrides(get_profile(value('noise_profile')),
                                                     overrides)
        self._chip = make_chip(self._kind, self._n_modes, self._topology, self.profile,
                               np.random.default_rng(value('seed')))
        self._declare(input_vector_declarations(structure.layout.n_modes))
        if structure.input_stage == 'modulators':
            self._chip.set_input_vector(input_vector(
                value('input_vector_real'), value('input_vector_imag'),
                structure.layout.n_modes))
        self._set_laser_power(float(value('laser_power_w')))
        self._sample_rate_hz = float(value('sample_rate_hz'))
        self._dt = 1.0 / self._sample_rate_hz
        self._lockstep = value('clock_mode') == 'lockstep'
        self._lockstep_timeout_s = float(value('lockstep_timeout_s'))
        self._startup_timeout_s = float(value('startup_timeout_s'))
        self._dark_samples = int(value('dark_samples'))
        self._max_samples = int(value('max_samples'))
        self._wait_for_observers = int(value('wait_for_observers'))
        self._truth_every = int(value('truth_every'))
        self._truth_sample = -1
        # Losses drawn from their own stream: the chip's physics stay those of its seed.
        self._loss_rng = np.random.default_rng([int(value('seed')), 18])
        self._drop = {'readings': float(value('drop_readings')),
                      'commands': float(value('drop_commands'))}
        self.dropped = {'readings': 0, 'commands': 0}
        self._heater_index = {h: i for i, h in enumerate(structure.heater_ids)}
        self._section_heater = {s: self._heater_index[s] for s in structure.all_section_ids
                                if s in self._heater_index}
        self._book = Lockstep(self._sample_rate_hz,
                              self._expected_from(value('expected_sections')),
                              int(value('recorder_window')) if self._lockstep else 0,
                              float(value('hold_after_silence_s')))
        self._voltages = np.full(len(structure.heater_ids), float(value('initial_voltage_v')))
        self._disturbances = Disturbances(self._chip, self._heater_index)
        self._laser_requested = True

        # Run state and counters.
        self._advance_pending = False
        self._started = False
        self._finished = False
        self._stopping = False
        self.samples_stepped = 0
        self.lockstep_timeouts = 0
        self._commands = CommandCheck(self.profile.heater_v_max)
        self._strays_seen: set[str] = set()
        self._last_timeout_missing: tuple[str, ...] = ()
        self._created_s = time.monotonic()
        self._startup_reported_s = 0.0   # wall time after the start of the last wait report
        self._rate_window = (time.monotonic(), 0)

        self._make_publishers(structure)
        self._command_subscriptions = {
            section_id: self.create_subscription(
                HeaterCommand, names.heater_command(section_id),
                partial(self._on_heater_command, section_id), qos.LOCKSTEP, raw=True)
            for section_id in self._section_heater}
        self._connections = Connections(self, self._command_subscriptions,
                                        self._photocurrents_publisher)
        self._recorded_subscription = None
        if self._lockstep:
            self._recorded_subscription = self.create_subscription(
                ClockMessage, names.RECORDED, self._on_recorded, qos.NEWEST)
        self.create_service(SetInputVector, names.SET_INPUT_VECTOR, self._on_set_input_vector)
        self.create_service(InjectDisturbance, names.INJECT_DISTURBANCE,
                            self._on_inject_disturbance)
        self.create_service(SetBool, names.SET_LASER, self._on_set_laser)
        self.create_service(GetHeaterVoltages, names.GET_HEATER_VOLTAGES,
                            self._on_get_heater_voltages)

        # Timers run on the steady clock: with use_sim_time the node's own
        # clock would follow the /clock this node publishes.
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wall = Clock(clock_type=ClockType.SYSTEM_TIME)
        self.create_timer(_DIAGNOSTICS_PERIOD_S, self._publish_diagnostics, clock=self._steady)
        self._timeout_timer = None
        self._startup_timer = None
        self._sample_timer = None
        if self._lockstep:
            # A zero-period timer, started when a sample is complete, steps the
            # chip on the executor's next turn (the EventsExecutor has no guard
            # conditions); a callback never steps more than once.
            self._advance_timer = self.create_timer(0.0, self._on_advance, clock=self._steady,
                                                    autostart=False)
            self._timeout_timer = self.create_timer(
                self._lockstep_timeout_s, self._on_lockstep_timeout, clock=self._steady,
                autostart=False)
            self._startup_timer = self.create_timer(_STARTUP_POLL_S, self._on_startup_poll,
                                                    clock=self._steady)
        else:
            self._sample_timer = self.create_timer(self._dt, self._on_sample_timer,
                                                   clock=self._steady)
        self.get_logger().info(
            f'{self._describe()}: {len(self._messages.layout.detector_ids)} detectors, '
            f'{len(self._section_heater)} heater command topics, {value("clock_mode")} at '
            f'{self._sample_rate_hz:g} Hz, {self._dark_samples} dark samples, '
            f'profile {value("noise_profile")}, seed {value("seed")}')
        if overrides:
            self.get_logger().info('profile overrides: ' + ', '.join(
                f'{name}={change!r}' for name, change in overrides.items()))

    # Parameters -----------------------------------------------------------
    def _declare(self, declarations: Sequence[Declaration]) -> None:
        for name, default, parameter_descriptor in declarations:
            self.declare_parameter(name, default, parameter_descriptor)

    def _value(self, name: str) -> Any:
        # get_parameter_or: an empty list from the command line or a YAML file
        # leaves expected_sections declared but not set (value None).
        return self.get_parameter_or(name).value

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            reason = check_parameter(parameter.name, parameter.value, self._structure,
                                     getattr(self, 'profile', None))
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        for parameter in parameters:
            if parameter.name == 'lockstep_timeout_s':
                self._lockstep_timeout_s = float(parameter.value)
                if self._timeout_timer is not None:
                    self._timeout_timer.timer_period_ns = int(self._lockstep_timeout_s * 1e9)
                    if self._running():
                        self._timeout_timer.reset()
            elif parameter.name == 'hold_after_silence_s':
                self._book.hold_after_silence_s = float(parameter.value)
            elif parameter.name == 'startup_timeout_s':
                self._startup_timeout_s = float(parameter.value)
            elif parameter.name in ('drop_readings', 'drop_commands'):
                self._drop[parameter.name[5:]] = float(parameter.value)
            elif parameter.name == 'truth_every':
                self._truth_every = int(parameter.value)
            elif parameter.name == 'laser_power_w':
                self._set_laser_power(float(parameter.value))
            elif parameter.name == 'expected_sections':
                self._book.expect(self._expected_from(parameter.value))
                self.get_logger().info(
                    f'lockstep now waits for {len(self._book.expected)} sections')
                self._request_advance_if_complete()
            elif parameter.name == 'max_samples':
                self._max_samples = int(parameter.value)
                if self._finished and not self._reached_max():
                    self._finished = False
                    self.get_logger().info(f'max_samples raised to {self._max_samples}: '
                                           'stepping again')
                    self._resume()

    def _set_laser_power(self, watts: float) -> None:
        applied = self._chip.set_laser_power(watts or self.profile.optical_power_w)
        self.get_logger().info(f'laser power into the chip {applied * 1e3:.3g} mW')

    def _expected_from(self, value: Sequence[str] | None) -> tuple[str, ...]:
        return expected_section_ids(value, tuple(self._section_heater))

    # Publishers -------------------------------------------------------------
    def _make_publishers(self, structure: ChipStructure) -> None:
        self._messages = SampleMessages(structure)
        self._photocurrents_publisher = self.create_publisher(
            Photocurrents, names.PHOTOCURRENTS, qos.LOCKSTEP_PUB)
        self._layout_publisher = self.create_publisher(DetectorLayout, names.DETECTORS,
                                                       qos.LATCHED)
        self._layout_publisher.publish(self._messages.layout)
        self._receiver_publisher = self.create_publisher(ReceiverReadings, names.RECEIVERS,
                                                         qos.LOCKSTEP_PUB)
        self._truth_publisher = self.create_publisher(GroundTruth, names.GROUND_TRUTH,
                                                      qos.GROUND_TRUTH_PUB)
        self._clock_publisher = (self.create_publisher(ClockMessage, names.CLOCK,
                                                       qos.LOCKSTEP_PUB)
                                 if self._lockstep else None)
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS,
                                                            qos.TELEMETRY_PUB)

    def _describe(self) -> str:
        if self._kind == 'paper':
            return 'paper chip'
        return f'{self._n_modes} x {self._n_modes} {self._topology} mesh chip'

    # Stepping -------------------------------------------------------------
    def _reached_max(self) -> bool:
        return self._max_samples > 0 and self._book.sample + 1 >= self._max_samples

    def _running(self) -> bool:
        return self._started and not self._finished and not self._stopping

    def _stamp(self, sample: int) -> Time:
        if self._lockstep:
            return RclpyTime(nanoseconds=self._book.sample_time_ns(sample)).to_msg()
        return self._wall.now().to_msg()

    def _unless_shut_down(self, publish: Callable[[], None]) -> None:
        """Run ``publish``; ignore its failure once Ctrl-C or SIGTERM shut the context down."""
        try:
            publish()
        except Exception:
            if self.context.ok():
                raise

    def _step_and_publish(self) -> None:
        """Step the chip with the voltages in force and publish the next sample."""
        self._unless_shut_down(self._step_and_publish_now)

    def _step_and_publish_now(self) -> None:
        sample = self._book.sample + 1
        self._chip.laser_on = self._laser_requested and sample >= self._dark_samples
        currents = self._chip.step(self._disturbances.applied(self._voltages), self._dt)
        stamp = self._stamp(sample)
        laser_on = self._chip.laser_on
        if self._clock_publisher is not None:
            self._clock_publisher.publish(ClockMessage(clock=stamp))
        messages = self._messages
        if not self._lost('readings'):
            self._photocurrents_publisher.publish(
                messages.photocurrents(currents, sample, laser_on, stamp))
        if not self._lost('readings'):
            self._receiver_publisher.publish(messages.receivers(currents, sample, laser_on,
                                                                stamp))
        self._book.published(sample)
        self.samples_stepped += 1
        if sample % self._truth_every == 0 or self._reached_max():
            self._publish_truth(stamp)
        if self._reached_max():
            self._finished = True
            if self._timeout_timer is not None:
                self._timeout_timer.cancel()
            if self._sample_timer is not None:
                self._sample_timer.cancel()
            self.get_logger().info(f'published {self._max_samples} samples (max_samples): '
                                   'stopped stepping')
        elif self._lockstep:
            self._timeout_timer.reset()
            self._request_advance_if_complete()

    def shutdown_pending(self) -> str | None:
        """Stop stepping; until a recorder holds the last sample, say what it lacks (runner)."""
        book = self._book
        if not self._stopping:
            self._stopping = True
            for timer in (self._sample_timer, self._timeout_timer):
                if timer is not None:
                    timer.cancel()
            self.get_logger().info(f'stopping: the last sample published is {book.sample}')
            self._unless_shut_down(self._publish_truth)
        if (self._recorded_subscription is None or book.sample < 0
                or self._recorded_subscription.get_publisher_count() == 0
                or book.recorder_holds(book.sample)):
            return None
        return (f'the recorder holds every lockstep topic up to sample '
                f'{book.recorded_sample()}, not yet to the last sample {book.sample}')

    def _publish_truth(self, stamp: Time | None = None) -> None:
        """Publish the ground truth of the last sample published, once."""
        sample = self._book.sample
        if sample >= 0 and sample != self._truth_sample:
            self._truth_sample = sample
            self._truth_publisher.publish(truth_message(
                self._chip, sample, stamp if stamp is not None else self._stamp(sample)))

    def _on_recorded(self, message: ClockMessage) -> None:
        self._book.recorded(RclpyTime.from_msg(message.clock).nanoseconds)
        self._request_advance_if_complete()

    def _request_advance_if_complete(self) -> None:
        if self._lockstep and self._running() and not self._advance_pending \
                and self._book.complete():
            self._advance_pending = True
            self._advance_timer.reset()

    def _on_advance(self) -> None:
        """Step once: every expected answer to the sample is in."""
        self._advance_timer.cancel()
        self._advance_pending = False
        if self._running() and self._book.complete():
            self._step_and_publish()

    def _on_lockstep_timeout(self) -> None:
        if not self._running():
            self._timeout_timer.cancel()
            return
        book = self._book
        if not book.recorder_caught_up():
            self.get_logger().warning(
                f'sample {book.sample}: waiting for the recorder (it holds every lockstep '
                f'topic up to sample {book.recorded_sample()}; recorder_window '
                f'{book.recorder_window})',
                throttle_duration_sec=_WARN_THROTTLE_S)
            return
        if book.waiting:
            self.lockstep_timeouts += 1
            missing = book.missing()
            self._last_timeout_missing = missing
            self.get_logger().warning(
                f'sample {book.sample}: no answer within {self._lockstep_timeout_s:g} s from '
                f'{list_ids(missing)}; stepping anyway ({self.lockstep_timeouts} lockstep '
                'timeouts so far)', throttle_duration_sec=_WARN_THROTTLE_S)
            # Cleanup, shutdown and a clean exit take the publisher with them.
            gone = book.hold(s for s in missing
                             if self._command_subscriptions[s].get_publisher_count() == 0)
            silent = book.timed_out()
            for held, why in ((gone, 'gone from the graph'),
                              (silent, f'silent for {book.hold_after_silence_s:g} s')):
                if held:
                    self.get_logger().warning(
                        f'holding {list_ids(held)} at the last command ({why}): stepping '
                        'without waiting for them until they answer again')
        self._step_and_publish()

    def _on_sample_timer(self) -> None:
        if self._finished:
            self._sample_timer.cancel()
            return
        self._started = True
        self._step_and_publish()

    def _resume(self) -> None:
        if not self._started:
            return
        if self._lockstep:
            self._timeout_timer.reset()
            self._request_advance_if_complete()
        else:
            self._sample_timer.reset()

    def unconnected(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """Return expected sections lacking a command publisher, topics lacking readers."""
        sections, topics = self._connections.unconnected(self._book.expected)
        if self._truth_publisher.get_subscription_count() < self._wait_for_observers:
            topics += (names.GROUND_TRUTH,)
        return sections, topics

    def startup_status(self, sections: tuple[str, ...], topics: tuple[str, ...],
                       waited: float) -> str:
        """Say what sample 0 still waits for (``unconnected``'s answer)."""
        expected = len(self._book.expected)
        return (f'waiting for sample 0 ({waited:.0f} s): {expected - len(sections)} of '
                f'{expected} expected sections connected (missing: {list_ids(sections) or "none"}'
                f'); topics with too few readers: {list_ids(topics) or "none"}; starting anyway '
                f'{self._startup_timeout_s:g} s after the start (startup_timeout_s)')

    def _on_startup_poll(self) -> None:
        sections, topics = self.unconnected()
        waited = time.monotonic() - self._created_s
        if sections or topics:
            if waited < self._startup_timeout_s:
                # A chip that waits in silence looks hung (a controller waiting for
                # an observer that was not started, say).
                if waited >= self._startup_reported_s + _STARTUP_REPORT_S:
                    self._startup_reported_s = waited
                    self.get_logger().info(self.startup_status(sections, topics, waited))
                return
            self.get_logger().warning(
                f'started after {waited:.1f} s (startup_timeout_s) with sections missing: '
                f'{list_ids(sections) or "none"}; topics with too few readers: '
                f'{list_ids(topics) or "none"}')
        else:
            self.get_logger().info(f'all {len(self._book.expected)} expected sections connected '
                                   f'after {waited:.2f} s: publishing sample 0')
        self._startup_timer.cancel()
        self.destroy_timer(self._startup_timer)
        self._startup_timer = None
        self._started = True
        self._step_and_publish()

    # Commands ---------------------------------------------------------------
    def _strays(self) -> tuple[str, ...]:
        """Return the stray command writers, warning once about each new one."""
        strays = self._connections.stray_writers()
        for stray in set(strays) - self._strays_seen:
            self.get_logger().warning(f'a node that is not the section writes its heater '
                                      f'commands ({stray}); the chip cannot tell its '
                                      'messages apart and applies them')
        self._strays_seen |= set(strays)
        return strays

    def _lost(self, kind: str) -> bool:
        """Draw whether one message of ``kind`` is lost (drop_readings, drop_commands)."""
        if self._drop[kind] and self._loss_rng.random() < self._drop[kind]:
            self.dropped[kind] += 1
            return True
        return False

    def _on_heater_command(self, section_id: str, data: bytes) -> None:
        # Raw: the two fields read from the CDR, not the whole message deserialised.
        if self._lost('commands'):
            return
        fields = heater_command_fields(data)
        if fields is None:
            self.get_logger().warning(f'{section_id}: {self._commands.unreadable()}',
                                      throttle_duration_sec=_WARN_THROTTLE_S)
            return
        sample, voltage = fields
        refusal, answers = self._commands.check(section_id, sample, voltage, self._book.sample)
        if refusal is None:
            self._voltages[self._section_heater[section_id]] = voltage
        else:
            self.get_logger().warning(f'{section_id}: {refusal}',
                                      throttle_duration_sec=_WARN_THROTTLE_S)
        if self._lockstep and answers:
            if self._book.command(section_id, sample):
                self.get_logger().info(f'{section_id} answers again: waited for from the next '
                                       'sample')
            if sample == self._book.sample:
                self._request_advance_if_complete()

    # Diagnostics ------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        self._unless_shut_down(self._publish_diagnostics_now)

    def _publish_diagnostics_now(self) -> None:
        array = DiagnosticArray(status=[self.report().status()])
        array.header.stamp = self._wall.now().to_msg()
        self._diagnostics_publisher.publish(array)

    def report(self) -> ChipReport:
        """Return the chip's state and counters; the rate is over the time since the last."""
        now = time.monotonic()
        start, stepped = self._rate_window
        rate = (self.samples_stepped - stepped) / max(now - start, 1e-9)
        self._rate_window = (now, self.samples_stepped)
        sections, topics = self.unconnected()
        return ChipReport(
            kind=self._kind, description=self._describe(), lockstep=self._lockstep,
            started=self._started, finished=self._finished, sample=self._book.sample,
            samples_stepped=self.samples_stepped, samples_per_s=rate,
            sample_rate_hz=self._sample_rate_hz, lockstep_timeouts=self.lockstep_timeouts,
            missing_sections=sections, short_topics=topics,
            missing_at_last_timeout=self._last_timeout_missing,
            holding_sections=tuple(s for s in self._book.expected if s in self._book.holding),
            rejected_commands=self._commands.rejected, future_commands=self._commands.future,
            stale_commands=self._commands.stale, dropped=dict(self.dropped),
            stray_writers=self._strays(),
            laser_requested=self._laser_requested,
            stuck_heaters=self._disturbances.stuck_heaters())


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run photonic_chip_node chip_node``."""
    try:
        run(lambda: [ChipNode()], args=args)
    except (ParameterException, ValueError) as error:
        get_logger('chip').fatal(f'invalid parameters: {error}')
        raise SystemExit(2) from None


if __name__ == '__main__':
    main()
