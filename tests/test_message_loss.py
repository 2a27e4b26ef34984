"""Message loss (issue 18): the paper gate locks with 10 % and 30 % of readings and commands lost.

The chip drops them on purpose (``drop_readings``, ``drop_commands``). A
section that misses a reading does not answer that sample; the lockstep
chip times out on it and steps with the command in force; the loss and the
timeouts show in its ``/diagnostics``.
"""

import pytest

from graph_harness import CONFIG_DIR, Graph, up_until_locked

pytestmark = pytest.mark.ros

TARGETS = {'gen_r0_psi': (0.5, 1), 'mzi_c0_r0_phi': (0.2061, 1), 'mzi_c0_r0_theta': (0.6836, 1)}


@pytest.mark.parametrize('loss', [0.1, 0.3])
def test_the_paper_gate_locks_while_messages_are_lost(ros_context, spin_until, loss):
    graph = Graph(ros_context, {'chip': 'paper', 'seed': 4, 'noise_profile': 'paper',
                                'lockstep_timeout_s': 0.02, 'drop_readings': loss,
                                'drop_commands': loss}, TARGETS)
    try:
        assert graph.spin_until(graph.locked, spin_until, 90.0), {
            s: graph.latest(s) for s in TARGETS}
        chip = graph.chip
        # And it holds the lock over 300 samples, enough to count the losses by.
        assert graph.spin_until(lambda: chip.samples_stepped >= 300, spin_until, 90.0)
        assert graph.locked(), {s: graph.latest(s) for s in TARGETS}
        published = chip.samples_stepped
        readings, commands = chip.dropped['readings'], chip.dropped['commands']
        # Two readings per sample (the photocurrents, the receivers), three commands.
        assert 0.5 * loss < readings / (2 * published) < 1.5 * loss, (readings, published)
        assert commands > 0 and chip.lockstep_timeouts > 0
        report = chip.report()
        values = {kv.key: kv.value for kv in report.status().values}
        assert values['readings dropped (drop_readings)'] == str(readings)
        assert 'messages dropped (fault injection)' in report.status().message
    finally:
        graph.close()


def test_a_4x4_mesh_locks_under_photonic_up_with_30_percent_lost(tmp_path):
    config = tmp_path / 'lossy.yaml'
    config.write_text((CONFIG_DIR / 'mesh4.yaml').read_text().replace(
        'clock_mode: lockstep', 'clock_mode: lockstep\n  lockstep_timeout_s: 0.02\n'
        '  drop_readings: 0.3\n  drop_commands: 0.3'))
    code, text = up_until_locked(config, tmp_path / 'up.log', 180)
    assert code == 0 and 'locked after' in text, text[-3000:]
