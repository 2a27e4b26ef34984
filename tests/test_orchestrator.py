"""The orchestrator through the graph: programming, products, bad input, preempt, cancel.

One paper-chip graph (``photonic up`` of paper_mvm.yaml, chip + hosted
controllers + orchestrator as processes) serves the tests of this module in
order: a product before programming, bad goals, the paper gate, the nine
products of the paper's Fig. 8, bad products, preemption, cancel, and
controllers that stop answering.
"""

import math
import os
import re
import signal
import time
from types import SimpleNamespace

import numpy as np
import pytest
import rclpy
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.node import Node

from graph_harness import mvm_config, start_up, stop
from photonic_interfaces.action import ProgramMesh
from photonic_interfaces.msg import SectionState
from photonic_interfaces.srv import MatrixVectorProduct, Verify
from photonic_mesh.structure import make_structure
from photonic_mesh.mvm import generator_vector, PAPER_MVM_INPUTS
from photonic_mesh.metrics import MvmErrors
from photonic_mesh.mzi import mzi_transfer
from photonic_ros import names, qos
from photonic_ros.runner import make_executor

pytestmark = pytest.mark.ros

PAPER_GATE = mzi_transfer(0.15 * np.pi, 1.8 * np.pi)
SECTIONS = make_structure('paper').section_ids


class Client:
    """A test client of the orchestrator on its own node and executor."""

    def __init__(self, context) -> None:
        self.node = Node('orchestrator_test_client', context=context)
        self.executor = make_executor('single', context)
        self.executor.add_node(self.node)
        self.action = ActionClient(self.node, ProgramMesh, '/orchestrator/program')
        self.multiply_client = self.node.create_client(MatrixVectorProduct,
                                                       '/orchestrator/multiply')
        self.states = {}
        for section_id in SECTIONS:
            self.node.create_subscription(
                SectionState, names.section_state(section_id),
                lambda msg: self.states.__setitem__(msg.section_id, msg), qos.TELEMETRY)

    def wait(self, future, timeout_s: float, what: str):
        deadline = time.monotonic() + timeout_s
        while not future.done():
            assert time.monotonic() < deadline, f'{what}: nothing within {timeout_s} s'
            self.executor.spin_once(timeout_sec=0.05)
        return future.result()

    def spin_until(self, condition, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            assert time.monotonic() < deadline, f'{what}: not within {timeout_s} s'
            self.executor.spin_once(timeout_sec=0.05)

    def send(self, unitary, n_modes=None, topology='', feedback=None):
        unitary = np.asarray(unitary, dtype=complex)
        goal = ProgramMesh.Goal(n_modes=n_modes or unitary.shape[0], topology=topology,
                                unitary_real=unitary.real.ravel().tolist(),
                                unitary_imag=unitary.imag.ravel().tolist())
        self.spin_until(self.action.server_is_ready, 30, 'the program action')
        handle = self.wait(self.action.send_goal_async(goal, feedback_callback=feedback),
                           10, 'goal acceptance')
        assert handle.accepted
        return handle

    def program(self, unitary, **kwargs):
        feedback = []
        handle = self.send(unitary, feedback=lambda m: feedback.append(m.feedback), **kwargs)
        outcome = self.wait(handle.get_result_async(), 120, 'programming')
        return outcome.status, outcome.result, feedback

    def set_parameter(self, name, value):
        """Set one of the orchestrator's parameters through its parameter service."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        client = self.node.create_client(SetParameters, '/orchestrator/set_parameters')
        try:
            self.spin_until(client.service_is_ready, 30, 'the parameter service')
            request = SetParameters.Request(
                parameters=[Parameter(name, value=value).to_parameter_msg()])
            response = self.wait(client.call_async(request), 10, f'setting {name}')
            assert response.results[0].successful, response.results[0].reason
        finally:
            self.node.destroy_client(client)

    def multiply(self, vector):
        vector = np.asarray(vector, dtype=complex)
        self.spin_until(self.multiply_client.service_is_ready, 30, 'the multiply service')
        request = MatrixVectorProduct.Request(input_real=vector.real.tolist(),
                                              input_imag=vector.imag.tolist())
        return self.wait(self.multiply_client.call_async(request), 120, 'a product')

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('orchestrator')
    config = mvm_config('paper_mvm', tmp)
    log = tmp / 'up.log'
    process = start_up(config, log)
    context = rclpy.Context()
    rclpy.init(context=context)
    client = Client(context)
    try:
        yield SimpleNamespace(client=client, process=process, log=log, tmp=tmp)
    finally:
        client.close()
        rclpy.try_shutdown(context=context)
        code = stop(process)
        assert code == 0, log.read_text()[-3000:]


def _targets(client):
    client.spin_until(lambda: set(client.states) == set(SECTIONS), 30, 'every section state')
    return {s: (round(m.target_pr, 12), m.slope) for s, m in client.states.items()}


def test_a_product_before_programming_is_refused(graph):
    response = graph.client.multiply(generator_vector(0.5, 1))
    assert not response.success
    assert 'nothing is programmed' in response.message


@pytest.mark.parametrize('case,matrix,n_modes,topology,expected', [
    ('not unitary', [[1, 0], [0, 2]], None, '', 'unitary'),
    ('NaN', [[math.nan, 0], [0, 1]], None, '', 'finite'),
    ('wrong size', np.eye(3), 2, '', 'need 4 values'),
    ('beyond the chip', np.eye(4), None, '', 'the chip has 2 modes'),
    ('unknown topology', np.eye(2), None, 'butterfly', 'allowed are clements, reck'),
    ('other topology', np.eye(2), None, 'reck', 'cannot implement a reck'),
])
def test_bad_goals_are_refused_and_the_mesh_keeps_its_targets(
        graph, case, matrix, n_modes, topology, expected):
    client = graph.client
    before = _targets(client)
    status, result, _ = client.program(matrix, n_modes=n_modes, topology=topology)
    assert status == GoalStatus.STATUS_ABORTED, case
    assert not result.success
    assert expected in result.message, result.message
    assert _targets(client) == before


def test_programming_the_paper_gate(graph):
    status, result, feedback = graph.client.program(PAPER_GATE)
    assert status == GoalStatus.STATUS_SUCCEEDED, result.message
    assert result.success
    targets = dict(zip(result.section_ids, result.target_prs))
    assert targets['mzi_c0_r0_phi'] == pytest.approx(0.2061, abs=1e-4)
    assert targets['mzi_c0_r0_theta'] == pytest.approx(0.6836, abs=1e-4)
    assert list(result.slopes) == [1, 1]
    assert np.allclose(result.calibration_real, [np.sqrt(0.5)] * 2)
    assert result.samples_to_lock > 0
    assert result.time_to_lock_s == pytest.approx(result.samples_to_lock * 1e-3, rel=1e-6)
    assert 0.1 < result.min_observability <= 0.5
    assert result.estimated_fidelity > 0.999
    assert len(result.receiver_offsets_rad) == 1
    assert feedback and feedback[-1].sections_total == 3
    assert max(f.sections_locked for f in feedback) == 3


def test_the_nine_products_of_the_paper(graph):
    client = graph.client
    products = [client.multiply(generator_vector(pr, slope)) for pr, slope in PAPER_MVM_INPUTS]
    assert all(p.success for p in products), [p.message for p in products]
    errors = MvmErrors(np.concatenate([p.power_errors for p in products]),
                       np.concatenate([p.phase_errors for p in products]))
    print(f'\nnine products: power {errors.power_bits:.2f} bits (paper 7.01), RMSE '
          f'{errors.power_rmse:.4f}; phase {errors.phase_bits:.2f} bits (paper 8.04), '
          f'mean |error| {1e3 * np.mean(np.abs(errors.phase_errors)):.1f} mrad; the '
          f'calibration vector {1e3 * products[0].phase_errors[0]:.1f} mrad')
    calibration = products[0]
    assert max(abs(e) for e in calibration.power_errors) < 2e-3
    # -7 to -21 mrad in 11 runs: the gate's own error at the calibration vector (the
    # receivers are calibrated at Supplement 1's state) plus the offsets' noise.
    assert abs(calibration.phase_errors[0]) < 0.03
    for p in products:
        expected = np.array(p.expected_real) + 1j * np.array(p.expected_imag)
        x = np.array(p.applied_real) + 1j * np.array(p.applied_imag)
        assert np.allclose(expected, PAPER_GATE @ x)
        assert sum(p.measured_power_ratios) == pytest.approx(1.0)
        assert p.last_sample - p.first_sample + 1 >= 100
    assert errors.power_rmse < 0.02
    assert errors.power_bits > 6.5
    assert errors.phase_bits > 6.5


@pytest.mark.parametrize('case,vector,expected', [
    ('wrong length', [1.0, 0.0, 0.0], 'the chip has 2 modes'),
    ('NaN', [math.nan, 1.0], 'finite'),
    ('zero', [0.0, 0.0], 'zero'),
    ('phase the generator cannot make', [1.0, 1j], '0 or pi'),
])
def test_bad_products_are_refused_and_the_program_stays(graph, case, vector, expected):
    response = graph.client.multiply(vector)
    assert not response.success, case
    assert expected in response.message, response.message


def test_verify_on_the_paper_chip_says_why_it_cannot(graph):
    client = graph.client.node.create_client(Verify, '/orchestrator/verify')
    try:
        graph.client.spin_until(client.service_is_ready, 30, 'the verify service')
        response = graph.client.wait(client.call_async(Verify.Request()), 60, 'verify')
    finally:
        graph.client.node.destroy_client(client)
    assert not response.success
    assert 'input modulators' in response.message, response.message


def test_after_bad_products_the_mesh_still_multiplies(graph):
    response = graph.client.multiply(generator_vector(0.5, 1))
    assert response.success, response.message
    assert max(abs(e) for e in response.power_errors) < 2e-3


def _controllers_pid(graph) -> int:
    """Return the pid of the process hosting the controllers, from ``photonic up``'s log."""
    match = re.search(r'started controllers \(pid (\d+)\)', graph.log.read_text())
    assert match, graph.log.read_text()[-2000:]
    return int(match.group(1))


def test_a_new_goal_preempts_the_running_one(graph):
    client = graph.client
    other = mzi_transfer(0.3 * np.pi, 1.5 * np.pi)
    # The controllers are stopped while both goals arrive, so the first cannot
    # end before the second is accepted however the machine schedules them
    # (a long calibration raced the second goal's acceptance on a loaded CI).
    client.spin_until(client.action.server_is_ready, 60, 'the program action')
    controllers = _controllers_pid(graph)
    os.kill(controllers, signal.SIGSTOP)
    try:
        first = client.send(PAPER_GATE)
        second = client.send(other)
    finally:
        os.kill(controllers, signal.SIGCONT)
    first_outcome = client.wait(first.get_result_async(), 120, 'the preempted goal')
    second_outcome = client.wait(second.get_result_async(), 120, 'the new goal')
    assert first_outcome.status == GoalStatus.STATUS_ABORTED
    assert 'preempted' in first_outcome.result.message
    assert second_outcome.status == GoalStatus.STATUS_SUCCEEDED, second_outcome.result.message
    targets = dict(zip(second_outcome.result.section_ids, second_outcome.result.target_prs))
    client.spin_until(lambda: abs(client.states['mzi_c0_r0_theta'].target_pr
                                  - targets['mzi_c0_r0_theta']) < 1e-12, 10, 'new targets')
    response = client.multiply(generator_vector(0.5, 1))
    assert response.success
    x = generator_vector(0.5, 1)
    assert np.allclose(np.array(response.expected_real) + 1j * np.array(response.expected_imag),
                       other @ x)


def test_cancel_holds_every_loop(graph):
    client = graph.client
    feedback = []
    handle = client.send(PAPER_GATE, feedback=lambda m: feedback.append(m))
    client.spin_until(lambda: feedback, 30, 'the first feedback')
    client.wait(handle.cancel_goal_async(), 10, 'the cancel request')
    outcome = client.wait(handle.get_result_async(), 60, 'the cancelled goal')
    assert outcome.status == GoalStatus.STATUS_CANCELED, outcome.result.message
    assert 'holds its command' in outcome.result.message
    client.spin_until(lambda: not any(client.states[s].active for s in SECTIONS), 10,
                      'every loop held')
    powers = {s: client.states[s].heater_power_w for s in SECTIONS}
    sample = max(m.sample for m in client.states.values())
    client.spin_until(lambda: min(m.sample for m in client.states.values()) > sample + 20, 30,
                      'more samples')
    assert {s: client.states[s].heater_power_w for s in SECTIONS} == powers
    assert 'nothing is programmed' in client.multiply(generator_vector(0.5, 1)).message


def test_controllers_that_stop_answering_fail_the_goal_not_the_orchestrator(graph):
    """Service calls that time out in concurrent tasks abort the goal; the graph goes on."""
    client = graph.client
    client.spin_until(client.action.server_is_ready, 60, 'the program action')
    controllers = _controllers_pid(graph)
    client.set_parameter('service_timeout_s', 3.0)
    os.kill(controllers, signal.SIGSTOP)
    try:
        status, result, _ = client.program(PAPER_GATE)
    finally:
        os.kill(controllers, signal.SIGCONT)
        client.set_parameter('service_timeout_s', 10.0)
    assert status == GoalStatus.STATUS_ABORTED, result.message
    assert re.search(r'(gen_r0_psi|mzi_c0_r0_\w+).*within 3 s', result.message), result.message
    assert graph.process.poll() is None, graph.log.read_text()[-3000:]
    status, result, _ = client.program(PAPER_GATE)
    assert status == GoalStatus.STATUS_SUCCEEDED, result.message
