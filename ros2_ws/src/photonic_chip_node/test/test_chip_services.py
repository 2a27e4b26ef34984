"""
Tests of the chip simulator node's services, parameters, profile overrides and executable.

The node runs as in ``test_chip_node.py`` (``chip_graph.py``). Every wait has a deadline.
"""

import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from ament_index_python.packages import get_package_prefix
import numpy as np
from photonic_chip_node.chip_node import ChipNode
from photonic_interfaces.srv import GetHeaterVoltages, InjectDisturbance, SetInputVector
from photonic_mesh.structure import make_structure
from photonic_ros import names
import pytest
from rclpy.exceptions import InvalidParameterValueException
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool

from chip_graph import (FakeController, NOMINAL_RESISTANCE_OHM, Observer, ROOT, stamp_ns,
                        unitary_of)


def _mesh_with_one_controlled_section(graph):
    structure = make_structure('mesh', 4)
    observer = graph.add(Observer(graph.context, structure))
    controller = graph.add(FakeController(graph.context, structure, {'mzi_c0_r0_phi': 5.0},
                                          auto=False))
    chip = graph.chip(chip='mesh', n_modes=4, noise_profile='ideal', dark_samples=0,
                      expected_sections=['mzi_c0_r0_phi'], initial_voltage_v=1.0,
                      lockstep_timeout_s=10.0, startup_timeout_s=10.0)
    assert graph.until(lambda: controller.latest() == 0)

    def step(voltage=5.0):
        """Answer the sample the chip waits on; return the next sample's ground truth."""
        sample = controller.latest()
        controller.answer('mzi_c0_r0_phi', sample, voltage)
        assert graph.until(lambda: controller.latest() == sample + 1
                           and observer.has_sample(sample + 1))
        return observer.truth_of(sample + 1)

    step()
    return observer, chip, step


def test_services_input_vector_disturbances_and_laser(graph):
    observer, chip, step = _mesh_with_one_controlled_section(graph)
    set_input = observer.create_client(SetInputVector, names.SET_INPUT_VECTOR)
    disturb = observer.create_client(InjectDisturbance, names.INJECT_DISTURBANCE)
    set_laser = observer.create_client(SetBool, names.SET_LASER)

    # set_input_vector: the next sample carries the normalised vector.
    vector = np.array([1.0, 1.0, 1j, 0.0])
    response = graph.call(set_input, SetInputVector.Request(real=vector.real.tolist(),
                                                            imag=vector.imag.tolist()))
    assert response.success and response.message == ''
    applied = np.array(response.applied_real) + 1j * np.array(response.applied_imag)
    assert np.allclose(applied, vector / np.linalg.norm(vector), atol=1e-12)
    truth = step()
    assert truth.sample == response.first_sample  # the first sample read with it
    inputs = np.array(truth.input_fields_real) + 1j * np.array(truth.input_fields_imag)
    outputs = np.array(truth.output_fields_real) + 1j * np.array(truth.output_fields_imag)
    assert np.allclose(inputs / np.linalg.norm(inputs), applied, atol=1e-12)
    assert np.allclose(outputs, unitary_of(truth) @ inputs, atol=1e-12)
    for real, imag, expected in (([1.0, 0.0, 0.0], [0.0, 0.0, 0.0], '4 inputs'),
                                 ([math.nan, 1.0, 0.0, 0.0], [0.0] * 4, 'NaN'),
                                 ([0.0] * 4, [0.0] * 4, 'no light'),
                                 ([1.7e308] * 4, [1.7e308] * 4, 'overflows')):
        response = graph.call(set_input, SetInputVector.Request(real=real, imag=imag))
        assert not response.success and expected in response.message
    response = graph.call(set_input, SetInputVector.Request(real=[1e-200, 0.0, 0.0, 0.0],
                                                            imag=[0.0] * 4))
    assert response.success and list(response.applied_real) == [1.0, 0.0, 0.0, 0.0]
    assert graph.call(set_input, SetInputVector.Request(real=vector.real.tolist(),
                                                        imag=vector.imag.tolist())).success

    # thermal_step moves the heater's actual phase by the value, nothing else.
    before = np.array(step().heater_phases_rad)
    response = graph.call(disturb, InjectDisturbance.Request(
        heater_id='mzi_c1_r1_theta', kind='thermal_step', value=0.25))
    assert response.success
    after = np.array(step().heater_phases_rad)
    index = list(observer.truth[-1].heater_ids).index('mzi_c1_r1_theta')
    change = after - before
    assert change[index] == pytest.approx(0.25, abs=1e-12)
    assert np.allclose(np.delete(change, index), 0.0, atol=1e-12)

    # stuck freezes the applied voltage until released (ideal profile: R = 500 ohm).
    heater = list(observer.truth[-1].heater_ids).index('mzi_c0_r0_phi')
    assert step(5.0).heater_powers_w[heater] == pytest.approx(25.0 / 500.0)
    assert graph.call(disturb, InjectDisturbance.Request(
        heater_id='mzi_c0_r0_phi', kind='stuck', value=2.0)).success
    assert step(5.0).heater_powers_w[heater] == pytest.approx(4.0 / 500.0)
    assert step(6.0).heater_powers_w[heater] == pytest.approx(4.0 / 500.0)
    assert graph.call(disturb, InjectDisturbance.Request(
        heater_id='mzi_c0_r0_phi', kind='release')).success
    assert step(6.0).heater_powers_w[heater] == pytest.approx(36.0 / 500.0)
    # get_heater_voltages: what the drivers hold (a restarted controller resumes from it).
    voltages = observer.create_client(GetHeaterVoltages, names.GET_HEATER_VOLTAGES)
    held = graph.call(voltages, GetHeaterVoltages.Request(heater_ids=['mzi_c0_r0_phi']))
    assert held.success and list(held.voltages_v) == [6.0] and held.sample == chip._book.sample
    every = graph.call(voltages, GetHeaterVoltages.Request())
    assert list(every.heater_ids) == list(observer.truth[-1].heater_ids)
    unknown = graph.call(voltages, GetHeaterVoltages.Request(heater_ids=['nope']))
    assert not unknown.success and 'unknown heaters nope' in unknown.message
    for request, expected in (
            (InjectDisturbance.Request(heater_id='nope', kind='stuck', value=1.0),
             'mzi_c0_r0_phi'),
            (InjectDisturbance.Request(heater_id='mzi_c0_r0_phi', kind='melt', value=1.0),
             'thermal_step, stuck, release'),
            (InjectDisturbance.Request(heater_id='mzi_c0_r0_phi', kind='stuck', value=-1.0),
             '[0, 10] V'),
            (InjectDisturbance.Request(heater_id='mzi_c0_r0_phi', kind='stuck', value=1000.0),
             '[0, 10] V (the range of the heater driver)'),
            (InjectDisturbance.Request(heater_id='mzi_c0_r0_phi', kind='thermal_step',
                                       value=1e12), '[-2 pi, 2 pi] rad')):
        response = graph.call(disturb, request)
        assert not response.success and expected in response.message

    # set_laser off: the next sample is dark (ideal profile: exactly zero).
    assert graph.call(set_laser, SetBool.Request(data=False)).success
    sample = step().sample
    for group in observer.groups:
        reading = observer.reading_of(group, sample)
        assert not reading.laser_on and max(reading.currents_a) == 0.0
    assert graph.call(set_laser, SetBool.Request(data=True)).success
    sample = step().sample
    assert observer.reading_of('inputs', sample).laser_on
    assert min(observer.reading_of('inputs', sample).currents_a[:3]) > 0.0
    assert chip.lockstep_timeouts == 0


def test_set_input_vector_refuses_the_paper_chip(graph):
    observer = graph.add(Observer(graph.context, make_structure('paper')))
    graph.chip(chip='paper', startup_timeout_s=0.0, max_samples=1)
    client = observer.create_client(SetInputVector, names.SET_INPUT_VECTOR)
    response = graph.call(client, SetInputVector.Request(real=[1.0, 0.0], imag=[0.0, 0.0]))
    assert not response.success and 'mesh chips only' in response.message


def test_realtime_chip_free_runs_at_its_rate_on_the_wall_clock(graph):
    observer = graph.add(Observer(graph.context, make_structure('paper')))
    chip = graph.chip(chip='paper', clock_mode='realtime', sample_rate_hz=200.0)
    assert graph.until(lambda: len(observer.truth) > 0)
    first = len(observer.truth)
    graph.spin_for(1.0)
    assert len(observer.truth) - first >= 100  # 200 expected; loose bound for busy machines
    assert observer.clock == []
    stamp_s = stamp_ns(observer.truth[-1].header.stamp) * 1e-9
    assert abs(stamp_s - time.time()) < 5.0
    assert chip.lockstep_timeouts == 0


def test_parameters_are_validated_with_clear_reasons(graph):
    for name, value, reason in (
            ('chip', 'quantum', 'allowed are paper, mesh'),
            ('noise_profile', 'loud', 'allowed are ideal, paper'),
            ('clock_mode', 'warp', 'allowed are lockstep, realtime'),
            ('expected_sections', ['mzi_c9_r9_phi'], 'valid sections are gen_r0_psi'),
            ('expected_sections', ['*', 'gen_r0_psi'], 'stands alone')):
        with pytest.raises(InvalidParameterValueException, match=reason):
            ChipNode(context=graph.context, parameter_overrides=[Parameter(name, value=value)])
    with pytest.raises(InvalidParameterValueException, match='n_modes'):
        ChipNode(context=graph.context, parameter_overrides=[Parameter('n_modes', value=65)])
    chip = graph.chip(chip='paper', startup_timeout_s=600.0)
    descriptors = chip.describe_parameters(['chip', 'lockstep_timeout_s', 'expected_sections'])
    assert descriptors[0].read_only and descriptors[0].description
    assert descriptors[1].floating_point_range[0].from_value == 0.001
    results = chip.set_parameters([Parameter('chip', value='mesh')])
    assert not results[0].successful
    results = chip.set_parameters([Parameter('lockstep_timeout_s', value=0.0)])
    assert not results[0].successful
    results = chip.set_parameters([Parameter('expected_sections', value=['gen_r0_psi'])])
    assert results[0].successful


def test_a_chip_waiting_for_sample_0_says_what_for(graph):
    chip = graph.chip(chip='paper', startup_timeout_s=600.0)
    text = chip.startup_status(*chip.unconnected(), 12.3)
    assert text.startswith('waiting for sample 0 (12 s): 0 of 3 expected sections connected '
                           '(missing: gen_r0_psi, '), text
    assert 'starting anyway 600 s after the start (startup_timeout_s)' in text


def test_the_laser_power_is_set_at_runtime_within_the_profiles_limit(graph):
    chip = graph.chip(chip='mesh', n_modes=4, startup_timeout_s=600.0)
    assert chip._chip.total_optical_power_w == chip.profile.optical_power_w
    [result] = chip.set_parameters([Parameter('laser_power_w', value=4e-3)])
    assert result.successful
    assert chip._chip.total_optical_power_w == 4e-3
    for bad, reason in ((0.5, 'must be 0 (the profile optical_power_w, 0.001 W) or in (0, 0.01]'),
                        (-1e-3, 'out of range')):
        [result] = chip.set_parameters([Parameter('laser_power_w', value=bad)])
        assert not result.successful
        assert 'laser_power_w' in result.reason and reason in result.reason, result.reason
    assert chip._chip.total_optical_power_w == 4e-3
    [result] = chip.set_parameters([Parameter('laser_power_w', value=0.0)])
    assert result.successful and chip._chip.total_optical_power_w == chip.profile.optical_power_w


@pytest.mark.parametrize('overrides, latency', [([], 0), (['command_latency_samples=2'], 2)],
                         ids=['profile-as-is', 'two-samples-late'])
def test_profile_overrides_change_the_chip_it_builds(graph, overrides, latency):
    """A command for sample k shows in the heater power of sample k + 1 + latency."""
    observer = graph.add(Observer(graph.context, make_structure('paper')))
    controller = graph.add(FakeController(graph.context, make_structure('paper'),
                                          {'gen_r0_psi': 0.0}, auto=False))
    chip = graph.chip(chip='paper', noise_profile='ideal', profile_overrides=overrides,
                      expected_sections=['gen_r0_psi'], dark_samples=0,
                      lockstep_timeout_s=10.0, startup_timeout_s=10.0, max_samples=8)
    assert chip.profile.command_latency_samples == latency
    assert chip.profile.name == ('ideal+overrides' if overrides else 'ideal')
    volts = [1.0 + k for k in range(7)]
    for sample, voltage in enumerate(volts):
        assert graph.until(lambda: controller.latest() == sample)
        controller.answer('gen_r0_psi', sample, voltage)
    assert graph.until(lambda: observer.has_sample(7))
    heater = list(observer.truth[0].heater_ids).index('gen_r0_psi')
    powers = [observer.truth_of(k).heater_powers_w[heater] for k in range(8)]
    expected = [0.0] * (1 + latency) + [v ** 2 / NOMINAL_RESISTANCE_OHM
                                        for v in volts[:7 - latency]]
    assert powers == pytest.approx(expected, abs=1e-15)


@pytest.mark.parametrize('entry, reason', [
    ('heater_tau=1e-3', "unknown profile parameter 'heater_tau'; allowed: .*"
                        'heater_time_constant_s, .*command_latency_samples'),
    ('command_latency_samples=two', 'profile_overrides: profile parameter '
                                    'command_latency_samples is int, got .two.'),
    ('command_latency_samples=-1', 'command_latency_samples must be an integer >= 0'),
    ('command_latency_samples', "'command_latency_samples' is not NAME=VALUE; NAME is one of "
                                '.*heater_time_constant_s'),
], ids=['unknown-name', 'bad-value', 'negative', 'no-equals'])
def test_bad_profile_overrides_are_rejected_with_what_is_allowed(graph, entry, reason):
    with pytest.raises(InvalidParameterValueException, match=reason):
        ChipNode(context=graph.context,
                 parameter_overrides=[Parameter('profile_overrides', value=[entry])])


def test_profile_overrides_are_read_only_and_a_bad_one_stops_the_executable(graph):
    chip = graph.chip(chip='paper', startup_timeout_s=600.0,
                      profile_overrides=['heater_time_constant_s=1e-3'])
    assert chip.profile.heater_time_constant_s == 1e-3
    descriptor = chip.describe_parameter('profile_overrides')
    assert descriptor.read_only and 'rin_db_per_hz' in descriptor.additional_constraints
    [result] = chip.set_parameters([Parameter('profile_overrides', value=['dac_bits=12'])])
    assert not result.successful
    script = Path(get_package_prefix('photonic_chip_node')) / 'lib' / 'photonic_chip_node' \
        / 'chip_node'
    process = subprocess.run(
        [sys.executable, str(script), '--ros-args', '-p', 'profile_overrides:=[heater_tau=1]'],
        capture_output=True, text=True, timeout=30.0, env=dict(os.environ))
    assert process.returncode == 2, process.stdout + process.stderr
    assert "unknown profile parameter 'heater_tau'; allowed:" in process.stderr + process.stdout


def test_example_parameter_file_configures_the_node(graph):
    config = ROOT / 'config' / 'chip.yaml'
    chip = graph.add(ChipNode(context=graph.context,
                              cli_args=['--ros-args', '--params-file', str(config)]))
    assert chip.get_parameter('chip').value == 'mesh'
    assert chip.get_parameter('n_modes').value == 4
    assert chip.get_parameter('expected_sections').value == ['*']
    assert chip.get_parameter('sample_rate_hz').value == 1000.0


def test_entry_point_runs_and_exits_cleanly_on_sigterm(graph, fastdds_shm_cleanup):
    observer = graph.add(Observer(graph.context, make_structure('paper')))
    # What `ros2 run photonic_chip_node chip_node` starts: the installed console script.
    script = Path(get_package_prefix('photonic_chip_node')) / 'lib' / 'photonic_chip_node' \
        / 'chip_node'
    assert script.is_file(), f'{script} missing: run make setup'
    process = subprocess.Popen(
        [sys.executable, str(script), '--ros-args',
         '-p', 'clock_mode:=realtime', '-p', 'sample_rate_hz:=100.0'],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=dict(os.environ))
    try:
        assert graph.until(lambda: len(observer.truth) >= 5, timeout_s=15.0)
        process.send_signal(signal.SIGTERM)
        output, _ = process.communicate(timeout=10.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 0, output.decode()
    assert b'Traceback' not in output, output.decode()
