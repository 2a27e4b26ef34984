"""Replaying the committed golden bag (bags/golden_paper2x2, the paper's 2x2 MVM run).

Re-record it with ``bash scripts/record_golden_bag.sh``.

The recorded photocurrents go, sample by sample, into fresh section
controllers configured only from what the bag holds of them (the latched
``/mesh/<id>/config``, the target, slope and lifecycle state of every
``/mesh/<id>/state``, the held power of the first command and, while a loop
is held, of its commands: the orchestrator's ``set_power``); each must answer
every sample with the heater command that was recorded, to ``REPLAY_RTOL``.

The bag was recorded on another machine. numpy picks its SIMD kernels
(arcsin, sqrt, sums) by CPU at run time, so the same code on the same inputs
can round differently in the last bit: the replay compares with a
tolerance, never bit for bit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message

from photonic_cli.bag_reader import iter_messages, open_bag
from photonic_interfaces.msg import HeaterCommand, Photocurrents, SectionConfig, SectionState
from photonic_interfaces.srv import SetPower
from photonic_ros import names, qos
from photonic_ros.runner import make_executor
from section_controller_node.section_controller import SectionController

pytestmark = pytest.mark.ros

GOLDEN = Path(__file__).resolve().parent.parent / 'bags' / 'golden_paper2x2'
SECTIONS = ('gen_r0_psi', 'mzi_c0_r0_phi', 'mzi_c0_r0_theta')
# SectionConfig fields that are the controller's parameters of the same name.
# Relative tolerance of a replayed heater command (power and voltage). A
# sample's command differs by a few ULP (~1e-16) between SIMD kernels, and
# the integrator carries such differences on: over the bag's ~1900 samples
# they add up to at most ~1e-12 (seen: 3.3e-16 at most, numpy with and without
# its AVX-512 kernels). A real change is far above: sine_gain 0.8 instead of
# 0.9 moves a command by ~1e-3 relative (the negative control below).
REPLAY_RTOL = 1e-9
CONFIG_PARAMETERS = ('target_pr', 'slope', 'law', 'integral_gain', 'sine_gain',
                     'locked_sine_gain', 'tolerance', 'lock_samples', 'lock_average',
                     'power_per_2pi_w', 'p_max_w', 'heater_resistance_ohm')


def _recorded():
    """Read the golden bag by sample (readings, commands, states) and each first config."""
    types = {names.PHOTOCURRENTS: Photocurrents}
    for s in SECTIONS:
        types.update({names.heater_command(s): HeaterCommand, names.section_state(s): SectionState,
                      names.section_config(s): SectionConfig})
    readings, commands, states, configs = {}, {}, {}, {}
    for topic, _, data in iter_messages(open_bag(GOLDEN), types):
        msg = deserialize_message(data, types[topic])
        if isinstance(msg, SectionConfig):
            configs.setdefault(msg.section_id, msg)
        elif isinstance(msg, Photocurrents):
            readings.setdefault(int(msg.sample), msg)
        elif isinstance(msg, HeaterCommand):
            commands.setdefault(int(msg.sample), {})[msg.section_id] = msg
        else:
            states.setdefault(int(msg.sample), {})[msg.section_id] = msg
    return readings, commands, states, configs


def _replay(ros_context, spin_until, changed=None, stop_at_first_mismatch=False):
    """Replay the golden bag into fresh controllers; return the commands that differ.

    ``changed`` maps a section id to parameters that override what the bag
    holds (the negative control). A command differs when its power or
    voltage is off by more than ``REPLAY_RTOL`` or its ``active`` flag is.
    """
    readings, commands, states, configs = _recorded()
    complete = [k for k in sorted(readings) if len(commands.get(k, {})) == len(SECTIONS)]
    assert complete and complete[0] == 0 and len(complete) > 1000
    assert complete == list(range(len(complete))), 'the golden bag has a gap'
    executor = make_executor('events', ros_context)
    nodes = {}
    for section_id in SECTIONS:
        config = configs[section_id]
        values = {name: getattr(config, name) for name in CONFIG_PARAMETERS}
        values.update(chip=config.chip, n_modes=int(config.n_modes),
                      initial_power_w=float(commands[0][section_id].power_w))
        values.update((changed or {}).get(section_id, {}))
        nodes[section_id] = SectionController(
            section_id, context=ros_context,
            parameter_overrides=[Parameter(n, value=v) for n, v in values.items()])
        executor.add_node(nodes[section_id])
    player = Node('golden_player', context=ros_context)
    executor.add_node(player)
    publisher = player.create_publisher(Photocurrents, names.PHOTOCURRENTS, qos.LOCKSTEP)
    answers = {}

    def on_command(msg):
        answers.setdefault(int(msg.sample), {})[msg.section_id] = msg
    for section_id in SECTIONS:
        player.create_subscription(HeaterCommand, names.heater_command(section_id), on_command,
                                   qos.LOCKSTEP)
    mismatches = []
    try:
        for node in nodes.values():
            node.trigger_configure()
        assert spin_until(executor, lambda: publisher.get_subscription_count() >= len(
            SECTIONS) and all(
            player.count_publishers(names.heater_command(s)) >= 1 for s in SECTIONS))
        for k in complete:
            for section_id, node in nodes.items():
                recorded = states.get(k, {}).get(section_id)
                if recorded is None:
                    continue  # telemetry not recorded for k: keep what the node has
                if bool(recorded.active) != node.active:
                    (node.trigger_activate if recorded.active else node.trigger_deactivate)()
                held = commands[k][section_id].power_w
                if not recorded.active and node._held_power() != held:
                    # The orchestrator's set_power (not recorded): its power is
                    # what the held loop answers with from this sample on.
                    assert node._on_set_power(SetPower.Request(power_w=held),
                                              SetPower.Response()).success
                if (node.get_parameter('target_pr').value, node.get_parameter('slope').value) \
                        != (recorded.target_pr, recorded.slope):
                    node.set_parameters_atomically([
                        Parameter('target_pr', value=float(recorded.target_pr)),
                        Parameter('slope', value=int(recorded.slope))])
            publisher.publish(readings[k])
            assert spin_until(executor, lambda: len(answers.get(k, {})) == len(SECTIONS),
                              timeout_s=5.0, step_s=0.01), f'sample {k}: {answers.get(k)}'
            for section_id in SECTIONS:
                got, want = answers[k][section_id], commands[k][section_id]
                if got.active != want.active or not np.allclose(
                        [got.power_w, got.voltage_v], [want.power_w, want.voltage_v],
                        rtol=REPLAY_RTOL, atol=0.0):
                    mismatches.append((k, section_id, got.power_w, want.power_w))
            answers.pop(k)
            if mismatches and stop_at_first_mismatch:
                break
    finally:
        executor.shutdown()
        for node in [*nodes.values(), player]:
            node.destroy_node()
    return mismatches


def test_the_golden_bag_replays_into_fresh_controllers_to_the_recorded_commands(
        ros_context, spin_until):
    mismatches = _replay(ros_context, spin_until)
    assert not mismatches, (f'{len(mismatches)} commands differ by more than rtol '
                            f'{REPLAY_RTOL}, first {mismatches[:5]}')


def test_the_replay_tolerance_still_catches_a_changed_gain(ros_context, spin_until):
    """Negative control: phi's sine_gain 0.8 instead of the recorded 0.9 must show."""
    mismatches = _replay(ros_context, spin_until, {'mzi_c0_r0_phi': {'sine_gain': 0.8}},
                         stop_at_first_mismatch=True)
    assert mismatches, 'sine_gain 0.8 replayed within tolerance of the recorded 0.9'
    sample, section_id, got, want = mismatches[0]
    assert section_id == 'mzi_c0_r0_phi'
    assert abs(got - want) > 1e3 * REPLAY_RTOL * abs(want), mismatches[0]


def _run_readings(structure):
    """Every sample of the golden bag's output detectors and receivers, by its layout."""
    from mvm_orchestrator.analysis import RunReadings
    from photonic_interfaces.msg import DetectorLayout
    types = {names.PHOTOCURRENTS: Photocurrents, names.DETECTORS: DetectorLayout}
    layouts, readings = [], []
    for topic, _, data in iter_messages(open_bag(GOLDEN), types):
        msg = deserialize_message(data, types[topic])
        (layouts if topic == names.DETECTORS else readings).append(msg)
    # The latched layout is in the bag and names the detectors as the structure does.
    assert [list(m.detector_ids) for m in layouts] == [list(structure.detector_ids)]
    outputs, diodes = structure.reading_indices()
    currents = np.array([m.currents_a for m in readings])
    return RunReadings(
        samples=np.array([m.sample for m in readings]),
        laser_on=np.array([bool(m.laser_on) for m in readings]),
        outputs_a=currents[:, outputs], receivers_a=currents[:, diodes.T])


def test_the_golden_run_s_metrics_come_back_from_its_raw_readings():
    """Offsets and every product recomputed from the bag's photocurrents, not its results."""
    import json
    from mvm_orchestrator.analysis import replay_products
    from mvm_orchestrator.parameters import parameter_table
    from photonic_mesh.structure import make_structure
    from photonic_mesh.mesh import decompose, MeshPhases
    from photonic_mesh.mvm import combined_errors, known_receiver_chi
    from photonic_mesh.mzi import mzi_transfer
    report = json.loads((GOLDEN / 'report.json').read_text())
    gate = mzi_transfer(0.15 * np.pi, 1.8 * np.pi)
    structure = make_structure('paper')
    run = _run_readings(structure)
    calibration_samples = {n: d for n, d, _ in parameter_table()}['calibration_samples']
    last = report['program']['calibration_sample']
    # Supplement 1: [1, 0] in, theta at pi/2 (the orchestrator's known state).
    phases = decompose(gate)
    known = known_receiver_chi(MeshPhases(phases.layout, np.array([np.pi / 2]), phases.phi,
                                          np.zeros(2)), [1.0, 0.0])
    products = [(np.array(p['applied_real']) + 1j * np.array(p['applied_imag']), *p['samples'])
                for p in report['products']]
    offsets, results = replay_products(run, gate, (last - calibration_samples + 1, last), known,
                                       products)
    assert np.allclose(offsets, report['program']['receiver_offsets_rad'], atol=1e-9)
    for result, recorded in zip(results, report['products']):
        assert np.allclose(result.measured_ratios, recorded['measured_power_ratios'], atol=1e-9)
        assert np.allclose(result.errors.phase_errors, recorded['phase_errors'], atol=1e-9)
    errors = combined_errors(results)
    summary = report['summary']
    assert len(results) == summary['products'] == 9
    assert errors.power_bits == pytest.approx(summary['power_bits'], abs=1e-9)
    assert errors.phase_bits == pytest.approx(summary['phase_bits'], abs=1e-9)
