"""``photonic mvm``: the whole experiment from one config, as ``make demo`` runs it.

Separate from test_orchestrator.py, whose module-wide graph would answer on
the same /orchestrator names.
"""

import json
import subprocess

import pytest

from graph_harness import mvm_config, photonic

pytestmark = pytest.mark.ros


def run_mvm(name, tmp_path):
    """Run ``photonic mvm`` on config/<name>.yaml; returns its stdout and JSON report."""
    report = tmp_path / 'report.json'
    done = subprocess.run([photonic(), 'mvm', str(mvm_config(name, tmp_path)),
                           '--report', str(report)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done.stdout, json.loads(report.read_text())


def test_photonic_mvm_on_a_4x4_mesh(tmp_path):
    stdout, results = run_mvm('mesh4_mvm', tmp_path)
    assert results['program']['estimated_fidelity_free_output_phases'] > 0.99
    assert len(results['products']) == 8
    assert results['summary']['power_rmse'] < 0.05
    assert results['summary']['phase_bits'] > 5.0
    assert 'power:' in stdout and 'bits' in stdout


LOCKSTEP_TOPICS = ('/chip/gen_r0/photocurrents', '/chip/mzi_c0_r0/photocurrents',
                   '/chip/receivers', '/mesh/gen_r0_psi/heater_command',
                   '/mesh/mzi_c0_r0_phi/heater_command', '/mesh/mzi_c0_r0_theta/heater_command')


def test_photonic_mvm_paper_records_a_bag_both_readers_accept(tmp_path):
    import warnings
    from rosbags.highlevel import AnyReader
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', DeprecationWarning)
        from mcap_ros2.reader import read_ros2_messages
    _, results = run_mvm('paper_mvm', tmp_path)
    summary = results['summary']
    assert summary['products'] == 9 and summary['power_bits'] > 6.5
    (bag,) = list((tmp_path / 'bags').iterdir())
    assert bag.name.endswith('_paper2x2_paper_mvm')
    (mcap_file,) = list(bag.glob('*.mcap'))
    samples = {t: [] for t in LOCKSTEP_TOPICS}
    mcap_counts = {}
    for message in read_ros2_messages(str(mcap_file)):
        topic = message.channel.topic
        mcap_counts[topic] = mcap_counts.get(topic, 0) + 1
        if topic in samples:
            samples[topic].append(message.ros_msg.sample)
    with AnyReader([bag]) as reader:
        rosbags_counts = {c.topic: c.msgcount for c in reader.connections}
        truth = [c for c in reader.connections if c.topic == '/chip/ground_truth']
        first = next(reader.messages(connections=truth))
        decoded = reader.deserialize(first[2], first[0].msgtype)
        assert decoded.n_modes == 2 and len(decoded.unitary_real) == 4
    assert {t: n for t, n in rosbags_counts.items() if n} == mcap_counts
    for topic, values in samples.items():
        # Every sample from 0 to the end, once: the chip waited for the recorder,
        # which subscribes to the ground truth after every other topic.
        assert values and min(values) == 0, (topic, min(values))
        assert sorted(values) == list(range(max(values) + 1)), (
            f'{topic}: {max(values) + 1 - len(set(values))} samples missing')
    last = max(max(v) for v in samples.values())
    assert all(max(v) >= last - 1 for v in samples.values())
