"""Tests of the section controller lifecycle node: wiring, parameters, locking, services.

A test-side lockstep chip (``FakePaperChip``) stands in for photonic_chip_node:
it steps the core's simulated paper chip (IDEAL profile, seeded) with the
voltages the controllers command, publishes each sample's Photocurrents per
detector group and waits for every section's answer before stepping again.
Every wait has a deadline; nodes and executors are destroyed after each test.
The chip and graph are in ``controller_graph.py``; the lifecycle transitions
and the ``hosted`` executable in ``test_section_controller_lifecycle.py``.
"""

from __future__ import annotations

import re

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from photonic_interfaces.msg import HeaterCommand, Photocurrents, SectionConfig, SectionState
from photonic_interfaces.srv import SetPower, SetTarget
from photonic_mesh.control import ControllerConfig
from photonic_mesh.profiles import IDEAL
from photonic_mesh.structure import make_structure
from photonic_ros import names, qos
from photonic_ros.runner import make_executor
import pytest
import rclpy
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from section_controller_node.parameters import parameter_table, validation_error
from section_controller_node.section_controller import SectionController
from section_controller_node.wiring import local_wiring

from controller_graph import (PAPER_TARGETS, DT_S, stamp, wrapped_phase, call)


# --- wiring (no ROS) -------------------------------------------------------------------

# Each section takes its detectors from the chip's one reading a sample.
@pytest.mark.parametrize('chip, n_modes, section_id', [
    ('paper', 2, 'gen_r0_psi'), ('paper', 2, 'mzi_c0_r0_phi'), ('paper', 2, 'mzi_c0_r0_theta'),
    ('mesh', 4, 'mzi_c0_r0_phi'), ('mesh', 4, 'mzi_c1_r1_phi'), ('mesh', 4, 'out_r2_delta'),
], ids=['paper-psi', 'paper-phi', 'paper-theta', 'mesh4-c0-phi', 'mesh4-c1-phi', 'mesh4-screen'])
def test_local_wiring_reads_exactly_the_sections_detectors_from_the_photocurrents(
        chip, n_modes, section_id):
    wiring = local_wiring(chip, n_modes, 'clements', section_id)
    ids = make_structure(chip, n_modes, 'clements').detector_ids
    assert wiring.input_topics == (names.PHOTOCURRENTS,)
    assert wiring.heater_id == section_id
    assert wiring.n_detectors == len(ids)
    assert [ids[i] for i in wiring.positions] == list(wiring.detector_ids)
    assert set(wiring.detector_ids) == {wiring.sensor_detector, *wiring.total_detectors,
                                        *wiring.amplitude_detectors}


@pytest.mark.parametrize('name, value, phrase', [
    ('target_pr', float('nan'), 'target_pr must lie in [0, 1], got nan'),
    ('tolerance', 0.7, 'tolerance must lie in [0, 0.5] (in (0, 0.5)), got 0.7'),
    ('state_every', 0, 'state_every must lie in [1, 1e+06]'),
    ('lock_samples', 2_000_000, 'lock_samples must lie in [1, 1e+06], got 2000000')])
def test_every_value_is_checked_against_its_descriptors_range(name, value, phrase):
    values = {n: default for n, default, _ in parameter_table('mzi_c0_r0_phi')}
    assert validation_error(values) is None
    values[name] = value
    assert phrase in validation_error(values)


def test_local_wiring_of_an_unknown_section_names_the_valid_ones():
    with pytest.raises(ValueError, match='no section .*mzi_c5_r0_phi.*gen_r0_psi'):
        local_wiring('paper', 2, 'clements', 'mzi_c5_r0_phi')


# --- the node --------------------------------------------------------------------------

def test_private_names_equal_the_shared_names_and_defaults_come_from_the_core(ros_context):
    node = SectionController('mzi_c0_r0_phi', context=ros_context)
    try:
        assert node.get_fully_qualified_name() == names.section_node('mzi_c0_r0_phi')
        assert node.resolve_topic_name('~/heater_command') == names.heater_command(
            'mzi_c0_r0_phi')
        assert node.resolve_topic_name('~/state') == names.section_state('mzi_c0_r0_phi')
        assert node.resolve_topic_name('~/config') == names.section_config('mzi_c0_r0_phi')
        assert node.resolve_service_name('~/set_target') == names.set_target('mzi_c0_r0_phi')
        assert node.get_parameter('section_id').value == 'mzi_c0_r0_phi'
        defaults = ControllerConfig()
        for name in ('law', 'integral_gain', 'sine_gain', 'locked_sine_gain', 'tolerance',
                     'lock_samples', 'lock_average', 'power_per_2pi_w', 'p_max_w',
                     'heater_time_constant_s', 'command_latency_samples'):
            assert node.get_parameter(name).value == getattr(defaults, name)
        assert node.get_parameter('heater_resistance_ohm').value == 500.0
        assert node.describe_parameter('topology').read_only
        assert node.describe_parameter('section_id').read_only
        assert node.lifecycle_state == 'unconfigured'
    finally:
        node.destroy_node()


def test_parameters_are_validated_with_a_reason_and_applied(graph_factory):
    graph = graph_factory(targets={'mzi_c0_r0_theta': (0.6836, 1)}, activate=False)
    node = graph.controllers['mzi_c0_r0_theta']
    rejected = [
        ('law', 'pid', 'unknown control law'),
        ('slope', 0, 'slope must be -1 or \\+1'),
        ('sine_gain', 0.0, 'sine gains'),
        ('p_max_w', 0.06, 'at least two'),
        ('topology', 'reck', 'read-only'),
        ('chip', 'mesh', 'clean the node up'),
        ('target_pr', 1.5, 'range|\\[0, 1\\]'),
        ('initial_power_w', 0.5, 'initial_power_w'),
        # Issue 18 item 7: 100 W was reported while the chip applied its 0.2 W.
        ('p_max_w', 100.0, 'needs 223.6 V into 500 ohm.*heater_v_max = 10 V.*<= 0.2 W'),
        ('heater_v_max', 5.0, 'heater_v_max = 5 V'),
    ]
    for name, value, reason in rejected:
        before = node.get_parameter(name).value
        [result] = node.set_parameters([Parameter(name, value=value)])
        assert not result.successful, name
        assert re.search(reason, result.reason), (name, result.reason)
        assert node.get_parameter(name).value == before
    with pytest.raises(ValueError, match='unknown chip'):
        SectionController('gen_r0_psi', context=graph.context,
                          parameter_overrides=[Parameter('chip', value='wafer')])
    configs = []
    graph.listener.create_subscription(SectionConfig, names.section_config('mzi_c0_r0_theta'),
                                       configs.append, qos.LATCHED)
    assert graph.spin(lambda: len(configs) == 1)
    [result] = node.set_parameters([Parameter('law', value='integral')])
    assert result.successful
    assert graph.spin(lambda: len(configs) == 2)
    assert configs[-1].law == 'integral'
    assert node._loop.section.config.law == 'integral'


def test_the_heater_lag_parameters_are_range_checked_and_build_the_loop(graph_factory):
    graph = graph_factory(targets={'gen_r0_psi': (0.3, 1)}, activate=False,
                          command_latency_samples=2, heater_time_constant_s=1e-4)
    node = graph.controllers['gen_r0_psi']
    config = node._loop.section.config
    assert (config.command_latency_samples, config.heater_time_constant_s) == (2, 1e-4)
    assert node.describe_parameter('command_latency_samples').integer_range[0].from_value == 0
    assert node.describe_parameter('heater_time_constant_s').floating_point_range[0] \
        .from_value == 0.0
    for name, value in (('command_latency_samples', -1), ('heater_time_constant_s', -1e-3)):
        [result] = node.set_parameters([Parameter(name, value=value)])
        assert not result.successful and name in result.reason
    # A change rebuilds the loop with it, as for the other control parameters.
    [result] = node.set_parameters([Parameter('command_latency_samples', value=1)])
    assert result.successful and node._loop.section.config.command_latency_samples == 1


@pytest.mark.parametrize('model, locks', [(2, True), (0, False)],
                         ids=['lag-aware', 'plain-step'])
def test_a_lag_model_of_two_samples_locks_a_chip_that_applies_commands_two_late(
        graph_factory, model, locks):
    late = IDEAL.with_changes(command_latency_samples=2)
    graph = graph_factory(targets={'gen_r0_psi': (0.3, 1)}, chip_profile=late,
                          command_latency_samples=model)
    # Seen: locked at sample 12 with the model; without it the step overshoots (no lock
    # in 300 samples).
    locked_at = graph.run_until_locked(max_samples=60)
    assert (locked_at is not None) == locks
    if locks:
        assert abs(graph.states['gen_r0_psi'].measured_pr - 0.3) < 1e-3


@pytest.mark.parametrize('law', ['sine', 'integral'])
def test_paper_sections_lock_to_the_paper_gate(graph_factory, law):
    graph = graph_factory(seed=1, law=law)
    locked_at = graph.run_until_locked(max_samples=400)
    assert locked_at is not None, {s: (m.measured_pr, m.target_pr) for s, m in
                                   graph.states.items()}
    for _ in range(20):
        graph.chip.step()
    sample = graph.chip.sample
    assert graph.spin(lambda: all(s.sample == sample for s in graph.states.values()))
    for section_id, (target, slope) in PAPER_TARGETS.items():
        state = graph.states[section_id]
        assert state.locked and state.active and not state.saturated
        assert state.lifecycle_state == 'active'
        assert abs(state.measured_pr - target) < 1e-3
        assert state.slope == slope
        assert state.loop_period_s == pytest.approx(DT_S)
        assert state.samples_answered == sample + 1
    chip = graph.chip.chip
    assert wrapped_phase(chip, 'mzi_c0_r0_phi') == pytest.approx(1.8 * np.pi, abs=5e-3)
    assert wrapped_phase(chip, 'mzi_c0_r0_theta') == pytest.approx(0.15 * np.pi, abs=5e-3)


def test_diagnostics_report_lock_state_and_heartbeat(graph_factory):
    graph = graph_factory(targets={'gen_r0_psi': (0.5, 1)})
    assert graph.run_until_locked() is not None
    reports = []
    graph.listener.create_subscription(DiagnosticArray, names.DIAGNOSTICS, reports.append,
                                       qos.TELEMETRY)

    def locked_report():
        for _ in range(3):  # keep the loop answering while waiting for the 1 Hz report
            graph.chip.step()
        return any(status.hardware_id == 'gen_r0_psi' and status.message == 'locked'
                   for report in reports for status in report.status)
    assert graph.spin(locked_report, 3.0)
    status = next(status for report in reports for status in report.status
                  if status.message == 'locked')
    values = {entry.key: entry.value for entry in status.values}
    assert status.level == DiagnosticStatus.OK and status.name.endswith('gen_r0_psi')
    assert values['lifecycle_state'] == 'active' and values['locked'] == 'True'
    assert float(values['loop_period_s']) == pytest.approx(DT_S)
    assert int(values['samples_answered']) > 0


def test_inactive_sections_hold_every_sample_and_activation_does_not_jump(graph_factory):
    graph = graph_factory(seed=2)
    assert graph.run_until_locked() is not None
    phi = graph.controllers['mzi_c0_r0_phi']
    assert phi.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
    held = [graph.chip.step()['mzi_c0_r0_phi'] for _ in range(10)]
    assert all(not command.active for command in held)
    assert len({command.voltage_v for command in held}) == 1
    assert [c.sample for c in held] == list(range(held[0].sample, held[0].sample + 10))
    assert phi.lifecycle_state == 'inactive'
    assert phi.trigger_activate() == TransitionCallbackReturn.SUCCESS
    first = graph.chip.step()['mzi_c0_r0_phi']
    assert first.active
    assert first.voltage_v == pytest.approx(held[-1].voltage_v, abs=1e-4)
    assert graph.run_until_locked() is not None


def test_inactive_section_that_never_commanded_holds_its_initial_power(graph_factory):
    graph = graph_factory(targets={'gen_r0_psi': (0.5, 1)}, activate=False, state_every=2)
    commands = [graph.chip.step()['gen_r0_psi'] for _ in range(6)]  # 3 dark, 3 lit
    expected = np.sqrt(graph.controllers['gen_r0_psi'].get_parameter('initial_power_w').value
                       * 500.0)
    assert all(c.voltage_v == pytest.approx(expected) and not c.active for c in commands)
    # Nothing changes while it holds: a state every second sample from the first (0, 2, 4).
    assert graph.spin(lambda: graph.states.get('gen_r0_psi', SectionState()).sample == 4)
    assert graph.states['gen_r0_psi'].samples_answered == 5


def test_a_state_comes_at_the_sample_of_every_change_between_the_decimated_ones(
        graph_factory):
    graph = graph_factory(targets={'gen_r0_psi': (0.3, 1)}, state_every=1000)
    node = graph.controllers['gen_r0_psi']
    sent = []

    class StatePublisher:
        """Keeps what the node publishes on ~/state."""

        def publish(self, msg):
            """Keep one state."""
            sent.append(msg)

    node._state_pub = StatePublisher()
    for _ in range(400):
        sample = graph.chip.sample + 1
        graph.chip.step()
        if node._loop.locked:
            break
    assert sent[-1].locked and sent[-1].sample == sample   # the lock, at its sample
    assert [s.sample for s in sent[:-1]] == [0]            # before it: the first answer
    before = len(sent)
    for _ in range(5):
        graph.chip.step()
    assert len(sent) == before                             # nothing changed: no state
    assert node.set_parameters([Parameter('target_pr', value=0.6)])[0].successful
    graph.chip.step()
    assert len(sent) == before + 1
    assert (sent[-1].sample, sent[-1].target_pr, sent[-1].locked) == (graph.chip.sample, 0.6,
                                                                      False)


def test_set_power_holds_an_open_loop_and_is_refused_while_closed(graph_factory):
    graph = graph_factory(targets={'gen_r0_psi': (0.5, 1)}, activate=False)
    client = graph.listener.create_client(SetPower, names.set_power('gen_r0_psi'))
    for power, reason in [(-0.01, 'power_w must lie in [0, p_max_w'),
                          (0.5, 'power_w must lie in [0, p_max_w'),
                          (float('nan'), 'power_w')]:
        response = call(graph, client, SetPower.Request(power_w=power))
        assert not response.success and reason in response.message
    response = call(graph, client, SetPower.Request(power_w=0.0))
    assert response.success
    commands = [graph.chip.step()['gen_r0_psi'] for _ in range(5)]
    assert all(c.voltage_v == 0.0 and c.power_w == 0.0 and not c.active for c in commands)
    node = graph.controllers['gen_r0_psi']
    assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
    assert graph.chip.step()['gen_r0_psi'].active
    response = call(graph, client, SetPower.Request(power_w=0.02))
    assert not response.success and 'deactivate it' in response.message
    assert graph.run_until_locked() is not None


def test_set_power_with_a_schedule_steps_the_held_heater_by_sample(graph_factory):
    graph = graph_factory(targets={'gen_r0_psi': (0.5, 1)}, activate=False)
    client = graph.listener.create_client(SetPower, names.set_power('gen_r0_psi'))
    assert call(graph, client, SetPower.Request(power_w=0.0)).success
    graph.chip.step()
    start = graph.chip.sample + 2
    for request, reason in [
            (dict(schedule_w=[0.01, 0.5]), 'schedule_w[1] must lie in [0, p_max_w'),
            (dict(schedule_w=[0.01]), 'samples_per_point must be >= 1'),
            (dict(schedule_w=[0.01], samples_per_point=1, start_sample=graph.chip.sample),
             f'start_sample {graph.chip.sample} has passed')]:
        response = call(graph, client, SetPower.Request(power_w=0.0, **request))
        assert not response.success and reason in response.message, response.message
        assert response.latest_sample == graph.chip.sample
    response = call(graph, client, SetPower.Request(
        power_w=0.03, schedule_w=[0.01, 0.02], start_sample=start, samples_per_point=2))
    assert response.success, response.message
    commands = {}
    for _ in range(7):
        command = graph.chip.step()['gen_r0_psi']
        commands[command.sample] = command.power_w
    assert [commands[start + k] for k in range(-1, 5)] == [0.0, 0.01, 0.01, 0.02, 0.02, 0.03]


def test_set_target_service_and_latched_config(graph_factory):
    graph = graph_factory(targets={'mzi_c0_r0_theta': (0.6836, 1)})
    client = graph.listener.create_client(SetTarget, names.set_target('mzi_c0_r0_theta'))
    response = call(graph, client, SetTarget.Request(target_pr=0.3, slope=-1))
    assert response.success and response.message == ''
    node = graph.controllers['mzi_c0_r0_theta']
    assert node.get_parameter('target_pr').value == 0.3
    assert node.get_parameter('slope').value == -1
    for request, reason in [(SetTarget.Request(target_pr=1.2, slope=1), 'target_pr'),
                            (SetTarget.Request(target_pr=float('nan'), slope=1), 'target_pr'),
                            (SetTarget.Request(target_pr=0.4, slope=0), 'slope')]:
        response = call(graph, client, request)
        assert not response.success and reason in response.message
    assert node.get_parameter('target_pr').value == 0.3
    # A subscriber that joins late still gets the current config (transient local).
    late = rclpy.create_node('late_listener', context=graph.context)
    graph.executor.add_node(late)
    try:
        configs = []
        late.create_subscription(SectionConfig, names.section_config('mzi_c0_r0_theta'),
                                 configs.append, qos.LATCHED)
        assert graph.spin(lambda: len(configs) > 0)
        config = configs[-1]
        assert (config.target_pr, config.slope) == (0.3, -1)
        assert config.section_id == config.heater_id == 'mzi_c0_r0_theta'
        assert (config.chip, config.n_modes, config.topology) == ('paper', 2, 'clements')
        assert config.sensor_detector == 'mzi_c0_r0_c1'
        assert list(config.total_detectors) == ['mzi_c0_r0_c1', 'mzi_c0_r0_c2']
        assert list(config.amplitude_detectors) == ['mzi_c0_r0_b2', 'mzi_c0_r0_c1',
                                                    'mzi_c0_r0_c2']
        assert list(config.input_topics) == [names.PHOTOCURRENTS]
        assert config.law == 'sine' and config.heater_resistance_ohm == 500.0
    finally:
        late.destroy_node()
    # The loop runs to the new target on the new slope.
    assert graph.run_until_locked() is not None
    assert graph.states['mzi_c0_r0_theta'].target_pr == 0.3


def test_dark_current_is_averaged_and_subtracted_from_the_chips_reading(
        ros_context, spin_until):
    executor = make_executor('events', ros_context)
    node = SectionController('mzi_c0_r0_phi', context=ros_context,
                             parameter_overrides=[Parameter('chip', value='paper'),
                                                  Parameter('state_every', value=1)])
    chip = rclpy.create_node('fake_chip', context=ros_context)
    try:
        for each in (node, chip):
            executor.add_node(each)
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        publisher = chip.create_publisher(Photocurrents, names.PHOTOCURRENTS, qos.LOCKSTEP)
        commands, states = [], []
        chip.create_subscription(HeaterCommand, names.heater_command('mzi_c0_r0_phi'),
                                 commands.append, qos.LOCKSTEP)
        chip.create_subscription(SectionState, names.section_state('mzi_c0_r0_phi'),
                                 states.append, qos.TELEMETRY)
        assert spin_until(executor, lambda: publisher.get_subscription_count() == 1, 10.0, 0.02)
        ids = ['mzi_c0_r0_b2', 'mzi_c0_r0_c1', 'mzi_c0_r0_c2', 'gen_r0_a1', 'gen_r0_a2']
        chip_ids = make_structure('paper', 2, 'clements').detector_ids

        def publish(sample, laser_on, currents):
            # Every other detector of the chip reads 1 A: the section must not take it.
            given = dict(zip(ids, currents))
            msg = Photocurrents(sample=sample, laser_on=laser_on,
                                currents_a=[float(given.get(d, 1.0)) for d in chip_ids])
            msg.header.stamp = stamp(sample, 2e-3)
            publisher.publish(msg)

        dark = np.array([3e-11, 4e-11, 5e-11, 1e-11, 2e-11])
        for sample, scale in enumerate((0.5, 1.5)):  # mean: the dark currents
            publish(sample, False, dark * scale)
        assert spin_until(executor, lambda: len(commands) == 2 and len(states) == 2, 5.0, 0.01)
        signal = np.array([2e-6, 3e-6, 1e-6, 4e-6, 4e-6])
        publish(2, True, dark + signal)
        assert spin_until(executor, lambda: len(states) == 3, 5.0, 0.01)
        state = states[-1]
        assert state.sample == 2 and commands[-1].sample == 2
        assert state.measured_pr == pytest.approx(2e-6 / 4e-6, rel=1e-9)
        assert state.amplitude == pytest.approx(0.5, rel=1e-9)  # equal inputs
        assert state.loop_period_s == pytest.approx(2e-3)
        assert state.lifecycle_state == 'inactive' and not state.active
        # A stale reading of an answered sample is ignored.
        publish(1, True, signal)
        spin_until(executor, lambda: len(commands) > 3, 0.3, 0.01)
        assert [c.sample for c in commands] == [0, 1, 2]
    finally:
        executor.shutdown()
        node.destroy_node()
        chip.destroy_node()
