"""``photonic mvm``: the whole experiment from one config, as ``make demo`` runs it.

Separate from test_orchestrator.py, whose module-wide graph would answer on
the same /orchestrator names.
"""

import json
import re
import subprocess

import pytest

from graph_harness import mvm_config, photonic, start_up, stop

pytestmark = pytest.mark.ros


def run_mvm(name, tmp_path, **parameters):
    """Run ``photonic mvm`` on config/<name>.yaml; return its stdout + stderr and report.

    The nodes' logs go to ``tmp_path/logs`` (the quiet default, in a known place).
    """
    report = tmp_path / 'report.json'
    done = subprocess.run([photonic(), 'mvm', str(mvm_config(name, tmp_path, **parameters)),
                           '--report', str(report), '--log-dir', str(tmp_path / 'logs')],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done.stdout + done.stderr, json.loads(report.read_text())


def test_photonic_mvm_on_a_4x4_mesh(tmp_path):
    output, results = run_mvm('mesh4_mvm', tmp_path)
    assert results['program']['estimated_fidelity_free_output_phases'] > 0.99
    # The screen locks, then moves by what the verify probes measure.
    assert re.search(r'then the output screen \(3 loops, moved by up to \d+ mrad',
                     results['program']['message'])
    # Ground truth (the report's evaluation only): the screen sets the output
    # phases against the calibration's screen-off reference, so the fidelity
    # with output phases is close to the one with them free.
    truth = results['ground_truth']
    assert truth['fidelity_free_output_phases'] > 0.99
    # The estimate is measured (the verify step), so it tracks the truth.
    assert 'measured with 24 probes' in results['program']['message']
    assert abs(results['program']['estimated_fidelity_free_output_phases']
               - truth['fidelity_free_output_phases']) < 1e-3
    assert truth['fidelity'] > 0.98
    assert truth['reference_sample'] <= results['program']['calibration_sample']
    assert len(results['products']) == 8
    assert results['summary']['power_rmse'] < 0.05
    assert results['summary']['phase_bits'] > 5.0
    assert 'power:' in output and 'bits' in output
    # Where the wall time went: the start, then each stage from the first sample.
    timeline = results['timeline']
    assert timeline['start_s'] > 0 and timeline['program_s'] > 0 and timeline['products_s'] > 0
    assert timeline['characterise_s'] == 0   # this config has no bring-up
    assert (timeline['start_s'] + timeline['program_s'] + timeline['products_s']
            <= timeline['total_s'])
    assert re.search(r"time: the chip's first sample [\d.]+ s after the start, then program "
                     r'[\d.]+ s, 8 products [\d.]+ s; [\d.]+ s in all', output), output
    # Quiet: the nodes' INFO lines are in their logs, not on the terminal.
    assert f'node logs in {tmp_path / "logs"}' in output
    assert '[INFO]' not in output, output
    logs = {path.name: path.read_text() for path in (tmp_path / 'logs').iterdir()}
    assert set(logs) == {'chip.log', 'controllers.log', 'orchestrator.log'}
    assert '[INFO]' in logs['orchestrator.log'] and 'recording every topic' in logs[
        'orchestrator.log']


def test_photonic_mvm_after_the_bring_up_plans_for_the_measured_mesh(tmp_path):
    from rosbags.highlevel import AnyReader
    saved = tmp_path / 'model.json'
    output, results = run_mvm('mesh4_bringup', tmp_path, passive_model_file=str(saved))
    assert 'characterised 6 MZIs' in results['characterisation']['message']
    assert results['timeline']['characterise_s'] > 0
    assert re.search(r'then characterise [\d.]+ s, program', output), output
    truth = results['ground_truth']['fidelity_free_output_phases']
    # The same chip and target planned on the ideal model reach 0.9962 (the test above).
    assert truth > 0.9995
    assert abs(results['program']['estimated_fidelity_free_output_phases'] - truth) < 1e-3
    assert results['summary']['power_bits'] > 7.0
    assert results['summary']['phase_bits'] > 7.0
    (bag,) = list((tmp_path / 'bags').iterdir())
    with AnyReader([bag]) as reader:
        model = [c for c in reader.connections if c.topic == '/orchestrator/passive_model']
        (entry,) = list(reader.messages(connections=model))
        decoded = reader.deserialize(entry[2], entry[0].msgtype)
    assert len(decoded.site_ids) == 6 and len(decoded.coupler_errors_rad) == 12
    assert decoded.first_sample == results['characterisation']['first_sample']
    # The model is saved, and a later run (no bring-up) plans for it.
    model = json.loads(saved.read_text())
    assert sum(model['coupler_errors_rad'], []) == list(decoded.coupler_errors_rad)
    later = tmp_path / 'later'
    later.mkdir()
    output, results = run_mvm('mesh4_mvm', later, passive_model_file=str(saved))
    assert 'characterisation' not in results
    assert results['ground_truth']['fidelity_free_output_phases'] > 0.9995


def test_photonic_mvm_locks_column_by_column(tmp_path):
    output, results = run_mvm('mesh4_mvm', tmp_path, acquisition='columns')
    message = results['program']['message']
    passes = int(re.search(r'column by column \((\d+) passes\)', message).group(1))
    assert 2 <= passes <= 5
    # Planned on the ideal model, as the first test: the couplers' errors cap it.
    truth = results['ground_truth']['fidelity_free_output_phases']
    assert truth > 0.99
    assert abs(results['program']['estimated_fidelity_free_output_phases'] - truth) < 1e-3


LOCKSTEP_TOPICS = ('/chip/photocurrents', '/chip/receivers', '/mesh/gen_r0_psi/heater_command',
                   '/mesh/mzi_c0_r0_phi/heater_command', '/mesh/mzi_c0_r0_theta/heater_command')
STATE_TOPICS = ('/mesh/gen_r0_psi/state', '/mesh/mzi_c0_r0_phi/state',
                '/mesh/mzi_c0_r0_theta/state')


def test_photonic_mvm_paper_records_a_bag_both_readers_accept(tmp_path):
    from rosbags.highlevel import AnyReader
    output, results = run_mvm('paper_mvm', tmp_path)
    summary = results['summary']
    assert summary['products'] == 9 and summary['power_bits'] > 6.5
    (bag,) = list((tmp_path / 'bags').iterdir())
    assert bag.name.endswith('_paper2x2_paper_mvm')
    rosbags_counts, mcap_counts, samples = _read_both(bag, LOCKSTEP_TOPICS + STATE_TOPICS)
    assert rosbags_counts == mcap_counts
    with AnyReader([bag]) as reader:
        truth = [c for c in reader.connections if c.topic == '/chip/ground_truth']
        first = next(reader.messages(connections=truth))
        decoded = reader.deserialize(first[2], first[0].msgtype)
        assert decoded.n_modes == 2 and len(decoded.unitary_real) == 4
    for topic, values in samples.items():
        # Every sample from 0 to the end, once: the chip waited for the recorder,
        # which subscribes to the ground truth after every other topic. The states
        # too: each controller read the chip only once its state writer had matched
        # the orchestrator's monitor and recorder.
        assert values and min(values) == 0, (topic, min(values))
        assert sorted(values) == list(range(max(values) + 1)), (
            f'{topic}: {max(values) + 1 - len(set(values))} samples missing')
    # The end too: photonic up stops the chip first, and the chip stays until
    # the recorder holds its last sample, the controllers' answers included.
    (last,) = re.findall(r'stopping: the last sample published is (\d+)',
                         (tmp_path / 'logs' / 'chip.log').read_text())
    assert {max(samples[t]) for t in LOCKSTEP_TOPICS} == {int(last)}
    assert all(max(samples[t]) <= int(last) for t in STATE_TOPICS)


def _read_both(bag, topics=LOCKSTEP_TOPICS):
    """Read a bag with rosbags and mcap_ros2: counts per topic, the samples of ``topics``."""
    import warnings
    from rosbags.highlevel import AnyReader
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', DeprecationWarning)
        from mcap_ros2.reader import read_ros2_messages
    (mcap_file,) = list(bag.glob('*.mcap'))
    samples = {t: [] for t in topics}
    mcap_counts = {}
    for message in read_ros2_messages(str(mcap_file)):
        topic = message.channel.topic
        mcap_counts[topic] = mcap_counts.get(topic, 0) + 1
        if topic in samples:
            samples[topic].append(message.ros_msg.sample)
    with AnyReader([bag]) as reader:
        rosbags_counts = {c.topic: c.msgcount for c in reader.connections if c.msgcount}
    return rosbags_counts, mcap_counts, samples


def test_a_recorder_killed_mid_run_leaves_a_readable_bag(tmp_path, fastdds_shm_cleanup):
    """SIGKILL the orchestrator's recorder process while it records; recover the bag.

    The orchestrator then stops (a run does not go on without its record), so
    photonic up stops the graph.
    """
    import os
    import re
    import signal
    import time
    from photonic_ros.bag import recover
    log = tmp_path / 'up.log'
    process = start_up(mvm_config('paper_mvm', tmp_path), log)
    try:
        deadline = time.monotonic() + 120
        pid = None
        while True:
            assert process.poll() is None, log.read_text()[-3000:]
            assert time.monotonic() < deadline, 'no bag of 2 MB within 120 s'
            found = re.search(r'recorder pid (\d+)\)', log.read_text())
            pid = int(found.group(1)) if found else None
            files = list((tmp_path / 'bags').glob('*/*.mcap'))
            if pid and files and files[0].stat().st_size > 2_000_000:
                break
            try:
                process.wait(0.2)  # returns early only if photonic up ended: asserted above
            except subprocess.TimeoutExpired:
                pass
        os.kill(pid, signal.SIGKILL)
        process.wait(60)
    finally:
        stop(process)
    text = log.read_text()
    assert process.returncode == 1 and 'orchestrator (exit 1) stopped' in text, text[-3000:]
    assert 'the recorder exited (-9) during the run' in text
    (bag,) = list((tmp_path / 'bags').iterdir())
    report = recover(bag)
    rosbags_counts, mcap_counts, samples = _read_both(bag)
    assert rosbags_counts == mcap_counts and sum(mcap_counts.values()) > 1000
    assert sum(mcap_counts.values()) == report.message_count
    for topic, values in samples.items():
        assert values and sorted(values) == list(range(max(values) + 1)), topic


def test_an_interrupted_photonic_mvm_exits_130_and_its_bag_is_closed(tmp_path):
    """Ctrl-C during programming: exit 130, and the recorder still closes a whole bag."""
    import signal
    import time
    from rosbags.highlevel import AnyReader
    log = tmp_path / 'mvm.log'
    with open(log, 'wb') as output:
        process = subprocess.Popen([photonic(), 'mvm', str(mvm_config('paper_mvm', tmp_path))],
                                   stdout=output, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        # A feedback line ('programming: 1/3 sections locked ...'): the chip is stepping
        # ('programming: sending the goal' can come before its sample 0).
        while not re.search(r'programming: \d+/\d+', log.read_text()):
            assert process.poll() is None, log.read_text()[-3000:]
            assert time.monotonic() < deadline, 'no programming feedback within 120 s'
            try:
                process.wait(0.2)  # returns early only if photonic mvm ended: asserted above
            except subprocess.TimeoutExpired:
                pass
        process.send_signal(signal.SIGINT)
        process.wait(90)
    finally:
        stop(process)
    text = log.read_text()
    assert process.returncode == 130, text[-3000:]
    assert 'photonic mvm: interrupted before the experiment finished' in text
    assert 'not clean' not in text, text[-3000:]
    (bag,) = list((tmp_path / 'bags').iterdir())
    from photonic_cli.bag_reader import open_bag
    open_bag(bag)  # BadBag if the MCAP ended without its footer (a recorder not closed)
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts['/chip/ground_truth'] > 0 and counts['/mesh/mzi_c0_r0_phi/heater_command'] > 0
