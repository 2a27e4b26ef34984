"""``GroundTruthLog.listen`` on a stand-in node: when it subscribes, and what it keeps."""

from types import SimpleNamespace

from photonic_cli.experiment import GroundTruthLog
from photonic_ros import names


class Node:
    """Records the subscriptions made and destroyed."""

    def __init__(self) -> None:
        self.live: dict[str, object] = {}

    def create_subscription(self, kind, topic, callback, qos):
        self.live[topic] = SimpleNamespace(topic=topic, callback=callback)
        return self.live[topic]

    def destroy_subscription(self, subscription) -> bool:
        return self.live.pop(subscription.topic, None) is not None


def test_at_once_it_reads_only_the_ground_truth():
    node = Node()
    GroundTruthLog().listen(node, at_once=True)
    assert set(node.live) == {names.GROUND_TRUTH}


def test_otherwise_the_chips_first_reading_swaps_the_readings_for_the_ground_truth():
    node, log = Node(), GroundTruthLog()
    log.listen(node, at_once=False)
    assert set(node.live) == {names.PHOTOCURRENTS}
    first = node.live[names.PHOTOCURRENTS].callback
    first(object())
    assert log.first_heard is not None
    assert set(node.live) == {names.GROUND_TRUTH}   # no reading of every sample from then on
    first(object())                                 # one queued before the destroy: harmless
    assert set(node.live) == {names.GROUND_TRUTH}
