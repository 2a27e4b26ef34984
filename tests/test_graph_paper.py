"""The paper's experiments through the real graph: chip node and lifecycle controllers on DDS.

Each test runs the chip in lockstep with real SectionController nodes in the
test's own ROS domain and judges the result on what the controllers report
and, for the matrix, on the chip's ground truth.
"""

import numpy as np
import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rclpy.parameter import Parameter

from graph_harness import Graph
from photonic_interfaces.srv import SetTarget
from photonic_mesh.mzi import mzi_transfer
from photonic_ros import names

pytestmark = pytest.mark.ros

PAPER_TARGETS = {'gen_r0_psi': (0.5, 1), 'mzi_c0_r0_phi': (0.2061, 1),
                 'mzi_c0_r0_theta': (0.6836, 1)}
PAPER_GATE = mzi_transfer(0.15 * np.pi, 1.8 * np.pi)


@pytest.fixture
def graphs(ros_context):
    made = []

    def make(*args, **kwargs):
        graph = Graph(ros_context, *args, **kwargs)
        made.append(graph)
        return graph

    yield make
    for graph in made:
        graph.close()


def call(graph, spin_until, service_type, name, request, timeout_s=10.0):
    # One client per service for the whole graph: a client destroyed and made
    # again for the same service once took over 10 s to see the server (CI).
    if name not in graph.clients:
        graph.clients[name] = graph.probe.create_client(service_type, name)
    client = graph.clients[name]
    assert graph.spin_until(client.service_is_ready, spin_until, timeout_s), f'{name} missing'
    future = client.call_async(request)
    assert graph.spin_until(future.done, spin_until, timeout_s), f'{name} did not answer'
    return future.result()


def change_state(graph, spin_until, section_id, transition_id):
    service = f'{names.section_node(section_id)}/change_state'
    response = call(graph, spin_until, ChangeState, service,
                    ChangeState.Request(transition=Transition(id=transition_id)))
    assert response.success


def run_to(graph, spin_until, sample, timeout_s=60.0):
    """Let the chip step to ``sample`` and stop there (max_samples)."""
    graph.chip.set_parameters([Parameter('max_samples', value=sample)])
    assert graph.spin_until(lambda: graph.sample >= sample - 1, spin_until, timeout_s)


def test_fig6a_psi_loop_follows_its_target_across_the_range(graphs, spin_until):
    graph = graphs({'chip': 'paper', 'seed': 2, 'noise_profile': 'paper'},
                   {'gen_r0_psi': (0.5, 1)}, common={'lock_average': 10})
    errors = []
    for target in (0.1, 0.3, 0.5, 0.7, 0.9):
        response = call(graph, spin_until, SetTarget, names.set_target('gen_r0_psi'),
                        SetTarget.Request(target_pr=target, slope=1))
        assert response.success, response.message
        graph.states['gen_r0_psi'].clear()
        assert graph.spin_until(lambda: graph.locked(target=target), spin_until, 30.0)
        count = len(graph.states['gen_r0_psi'])
        assert graph.spin_until(lambda: len(graph.states['gen_r0_psi']) >= count + 20,
                                spin_until, 30.0)
        measured = np.mean([s.measured_pr for s in graph.states['gen_r0_psi'][-20:]])
        errors.append(measured - target)
    rms = float(np.sqrt(np.mean(np.square(errors))))
    print(f'Fig. 6a through the graph: RMS error {rms:.2e} over 5 targets (paper: 4.6e-4)')
    assert rms < 1e-3


def test_fig6c_loop_off_drifts_and_on_again_restores(graphs, spin_until):
    # 10 Hz samples, so the 10 min with the loop off (the paper: 16 min) pass in
    # 6000 samples; drift is 1 mrad/sqrt(s) per heater (paper profile).
    graph = graphs({'chip': 'paper', 'seed': 4, 'noise_profile': 'paper',
                    'sample_rate_hz': 10.0, 'max_samples': 400},
                   {'gen_r0_psi': (0.5, 1)}, common={'lock_average': 10})
    run_to(graph, spin_until, 400)
    assert graph.locked()
    locked = np.array([s.measured_pr for s in graph.states['gen_r0_psi'][-200:]])
    change_state(graph, spin_until, 'gen_r0_psi', Transition.TRANSITION_DEACTIVATE)
    start = len(graph.states['gen_r0_psi'])
    run_to(graph, spin_until, 6400)
    held = graph.states['gen_r0_psi'][start:]
    assert all(not s.active for s in held[5:])
    # The drift is a random walk: judge its largest excursion (10-sample means).
    excursion = np.convolve([s.measured_pr - 0.5 for s in held], np.ones(10) / 10, 'valid')
    drift = float(np.max(np.abs(excursion)))
    print(f'Fig. 6c: locked std {locked.std():.1e}, largest drift with the loop off '
          f'{drift:.1e}')
    assert drift > 10 * locked.std()
    change_state(graph, spin_until, 'gen_r0_psi', Transition.TRANSITION_ACTIVATE)
    graph.chip.set_parameters([Parameter('max_samples', value=0)])
    graph.states['gen_r0_psi'].clear()
    assert graph.spin_until(graph.locked, spin_until, 30.0)
    assert abs(graph.latest('gen_r0_psi').error) < 1e-3


@pytest.mark.parametrize('phi_slope, phi_expected', [(1, 1.8), (-1, 1.2)],
                         ids=['eq6', 'wrong-branch'])
def test_paper_gate_locks_to_eq6_and_the_wrong_branch_elsewhere(graphs, spin_until, phi_slope,
                                                                phi_expected):
    targets = dict(PAPER_TARGETS, mzi_c0_r0_phi=(0.2061, phi_slope))
    graph = graphs({'chip': 'paper', 'seed': 5, 'noise_profile': 'ideal'}, targets)
    assert graph.spin_until(graph.locked, spin_until, 30.0)
    for section_id, (target, slope) in targets.items():
        state = graph.latest(section_id)
        assert abs(state.measured_pr - target) < 1e-3 and state.slope == slope
    assert graph.spin_until(lambda: graph.truth is not None, spin_until, 5.0)
    assert graph.truth_phase('mzi_c0_r0_phi') == pytest.approx(phi_expected * np.pi, abs=5e-3)
    if phi_slope == 1:
        assert graph.truth_phase('mzi_c0_r0_theta') == pytest.approx(0.15 * np.pi, abs=5e-3)
        np.testing.assert_allclose(graph.truth_unitary(), PAPER_GATE, atol=2e-3)
    else:
        overlap = abs(np.trace(PAPER_GATE.conj().T @ graph.truth_unitary())) ** 2 / 4
        assert overlap < 0.5


def test_fig7_theta_loop_jumps_to_keep_its_slope_while_phi_sweeps(graphs, spin_until):
    period_w, resistance = 50e-3, 500.0
    sweep_start, sweep_samples = 300, 1200
    # The probe drives phi: held at 0 W, then swept over 1.1 periods.

    def phi_voltage(sample):
        fraction = min(max(sample - sweep_start, 0) / sweep_samples, 1.0)
        return float(np.sqrt(1.1 * period_w * fraction * resistance))

    graph = graphs({'chip': 'paper', 'seed': 6, 'noise_profile': 'ideal'},
                   {'gen_r0_psi': (0.5, 1), 'mzi_c0_r0_theta': (0.5, 1)},
                   driven={'mzi_c0_r0_phi': phi_voltage})
    run_to(graph, spin_until, sweep_start)
    assert graph.locked()
    run_to(graph, spin_until, sweep_start + sweep_samples, timeout_s=120.0)
    states = [s for s in graph.states['mzi_c0_r0_theta'] if s.sample >= sweep_start]
    errors = np.abs([s.error for s in states])
    power = np.array([s.heater_power_w for s in states])
    # Where the slope sign would flip, the theta command moves to the other
    # branch: at least a quarter period within a few samples.
    moves = np.abs(power[5:] - power[:-5])
    jumps = np.flatnonzero(moves >= period_w / 4)
    print(f'Fig. 7: {len(jumps)} samples inside jumps; largest 5-sample move '
          f'{moves.max() * 1e3:.1f} mW; PR(C) error above 1e-2 on '
          f'{np.count_nonzero(errors > 1e-2)} of {len(errors)} samples')
    assert jumps.size > 0
    outside = np.ones(len(errors), dtype=bool)
    for jump in jumps:
        outside[max(0, jump - 20):jump + 30] = False
    assert np.all(errors[outside] < 1e-2)
    assert np.count_nonzero(~outside) < 0.25 * len(errors)


def test_paper_gate_locks_in_real_time_too(graphs, spin_until):
    """The chip free-runs at its sample rate on the wall clock; loops still lock."""
    graph = graphs({'chip': 'paper', 'seed': 7, 'noise_profile': 'paper', 'clock_mode': 'realtime',
                    'sample_rate_hz': 200.0}, PAPER_TARGETS,
                   common={'lock_average': 10, 'use_sim_time': False})
    assert graph.spin_until(graph.locked, spin_until, 30.0)
    periods = [s.loop_period_s for s in graph.states['mzi_c0_r0_phi'][-50:]]
    assert 0.5 / 200 < np.median(periods) < 2.0 / 200
