"""SampleGaps: the samples a recorded stream skipped."""

import pytest
from photonic_interfaces.msg import HeaterCommand
from photonic_ros.bag.gaps import SampleGaps

COMMAND = 'photonic_interfaces/msg/HeaterCommand'


def test_a_jump_is_a_gap_and_repeats_or_older_samples_are_not():
    gaps = SampleGaps()
    assert gaps.watch('/c', COMMAND)
    assert not gaps.watch('/s', 'photonic_interfaces/msg/SectionState')   # decimated
    found = [gaps.add('/c', k) for k in (0, 1, 2, 2, 1, 3, 7, 8, 20)]
    assert [g for g in found if g] == [(3, 7), (8, 20)]
    samples = gaps.topics['/c']
    assert (samples.first, samples.last, samples.count, samples.missing()) == (0, 20, 9, 14)
    assert gaps.report() == ['/c: 14 messages missing (samples 4..6, 9..19)']


def test_a_strided_topic_loses_only_what_is_off_its_most_common_step():
    gaps = SampleGaps()
    gaps.watch('/truth', 'photonic_interfaces/msg/GroundTruth')
    for sample in [*range(0, 100, 10), 150, 160, 170, 173]:   # 100..140 lost; 173 the last
        assert gaps.add('/truth', sample) is None              # judged at the end
    assert gaps.topics['/truth'].stride() == 10
    assert gaps.topics['/truth'].missing() == 5
    assert gaps.report() == ['/truth: 5 messages missing (samples 91..149)']


@pytest.mark.ros
def test_the_recorder_says_which_samples_a_topic_lost(ros_context, spin_until, tmp_path):
    """Issue 18 item 6: a bag lost 454 ground-truth samples and the recorder said nothing."""
    from photonic_ros import qos
    from photonic_ros.recorder import Recorder
    from photonic_ros.runner import make_executor
    from rclpy.node import Node

    source = Node('gap_source', context=ros_context)
    publisher = source.create_publisher(HeaterCommand, '/gap_test/command', qos.LOCKSTEP)
    recorder = Recorder(tmp_path / 'gaps', node_name='gap_recorder', context=ros_context,
                        topics=['/gap_test/command'], discovery_period_s=0.1)
    executor = make_executor('events', ros_context)
    executor.add_node(source)
    executor.add_node(recorder)
    try:
        assert spin_until(executor, lambda: publisher.get_subscription_count() == 1, 15.0)
        for sample in (0, 1, 2, 6, 7):
            publisher.publish(HeaterCommand(sample=sample))
        topic = '/gap_test/command'
        assert spin_until(executor, lambda: recorder.counts.get(topic) == 5, 10.0)
        assert recorder.gaps.report() == [f'{topic}: 3 messages missing (samples 3..5)']
    finally:
        recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        source.destroy_node()
