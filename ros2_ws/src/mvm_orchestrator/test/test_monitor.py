"""The orchestrator's ``MeshMonitor`` fed section states directly (no graph)."""

import math

import numpy as np
from photonic_interfaces.msg import SectionState
from photonic_mesh.structure import make_structure
import pytest

from mvm_orchestrator.monitor import MeshMonitor

SECTION = 'mzi_c0_r0_theta'


@pytest.fixture
def monitor(ros_context):
    node = MeshMonitor(make_structure('paper'), pr_window=10, context=ros_context)
    yield node
    node.destroy_node()


def feed(monitor, samples, pr, active=True, locked=False, target=0.5):
    for sample in samples:
        monitor._on_state(SECTION, SectionState(section_id=SECTION, sample=sample,
                                                measured_pr=pr, active=active, locked=locked,
                                                target_pr=target, slope=1))


def test_pr_mean_averages_the_last_window_of_active_states(monitor):
    assert math.isnan(monitor.pr_mean(SECTION))
    feed(monitor, range(0, 10), 0.2)
    feed(monitor, range(10, 15), 0.9, active=False)  # holding: not the loop's PR
    assert math.isnan(monitor.pr_mean(SECTION))
    feed(monitor, range(15, 20), 0.4)
    assert monitor.pr_mean(SECTION) == pytest.approx(0.4)  # only states after the hold
    feed(monitor, range(20, 300, 10), 0.45)                # decimated: the last 10 states
    assert monitor.pr_mean(SECTION) == pytest.approx(0.45)


def test_pr_mean_never_mixes_states_of_another_lock_or_target(monitor):
    # A lagging monitor lost states between; the lock flag says where the lock began.
    feed(monitor, range(0, 10), 0.2)
    feed(monitor, range(100, 103), 0.5, locked=True)
    assert monitor.pr_mean(SECTION) == pytest.approx(0.5)
    feed(monitor, range(103, 105), 0.7, locked=True, target=0.7)
    assert monitor.pr_mean(SECTION) == pytest.approx(0.7)


def test_a_new_wait_asks_only_its_own_predicate_and_a_message_asks_the_rest(monitor):
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor(context=monitor.context)
    asked = {'pending': 0, 'ready': 0}
    flag = {'pending': False}

    def pending() -> bool:
        asked['pending'] += 1
        return flag['pending']

    def ready() -> bool:
        asked['ready'] += 1
        return True

    waiting = monitor.wait_for(pending, executor)
    for _ in range(50):                  # a program's calls at once, each ready
        assert monitor.wait_for(ready, executor).done()
    assert asked == {'pending': 1, 'ready': 50} and not waiting.done()
    flag['pending'] = True
    feed(monitor, [0], 0.5)              # a message asks what is still pending
    assert waiting.done() and asked['ready'] == 50
    feed(monitor, [1], 0.5)
    assert asked['pending'] == 2         # and a resolved one is asked no more
    executor.shutdown()


def test_a_record_keeps_the_lit_samples_of_its_window_and_ends_at_its_last(ros_context):
    from photonic_interfaces.msg import Photocurrents
    from rclpy.executors import SingleThreadedExecutor
    structure = make_structure('mesh', 4, 'clements')
    monitor = MeshMonitor(structure, all_detectors=True, context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    n = len(structure.detector_ids)
    record = monitor.record(5, 8, executor)
    for sample in range(4, 8):
        monitor._on_photocurrents(Photocurrents(sample=sample, laser_on=sample != 6,
                                                currents_a=[float(sample)] * n))
    assert not record.done()
    monitor._on_photocurrents(Photocurrents(sample=9, laser_on=True, currents_a=[9.0] * n))
    ids, currents = record.result()   # sample 8 was lost: 9 ends the window
    assert ids.tolist() == [5, 7]     # 4 before it, 6 dark, 9 after it
    assert currents.shape == (2, structure.n_transparent) and currents[:, 0].tolist() == [5, 7]
    # Given up (a sweep sent again): the next sample drops it, with a cancelled collection.
    given_up, collection = monitor.record(10, 900, executor), monitor.collect(5, 9, executor)
    given_up.cancel()
    collection.cancel()
    monitor._on_photocurrents(Photocurrents(sample=10, laser_on=True, currents_a=[10.0] * n))
    assert monitor._windows == [] and monitor._collections == []
    executor.shutdown()
    monitor.destroy_node()


def test_a_collection_past_a_change_takes_the_samples_already_heard(ros_context):
    from photonic_interfaces.msg import Photocurrents
    from rclpy.executors import SingleThreadedExecutor
    from mvm_orchestrator.monitor import RECENT_SAMPLES
    structure = make_structure('mesh', 4, 'clements')
    monitor = MeshMonitor(structure, context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    n = len(structure.detector_ids)
    outputs, _ = structure.reading_indices()

    def hear(sample, laser_on=True):
        monitor._on_photocurrents(Photocurrents(sample=sample, laser_on=laser_on,
                                                currents_a=[float(sample)] * n))
    for sample in range(10):
        hear(sample, laser_on=sample != 7)
    # The change came at sample 5: 6, 8 and 9 are heard (7 was dark), 10 completes it.
    collection = monitor.collect(4, 5, executor)
    assert not collection.done()
    hear(10)
    reading = collection.result()
    assert (reading.first_sample, reading.last_sample, reading.count) == (6, 10, 4)
    assert reading.outputs_a.tolist() == [np.mean([6, 8, 9, 10])] * len(outputs)
    # Enough heard already: done at once, with the first ones past the change.
    assert monitor.collect(2, 7, executor).result().count == 2
    assert monitor.collect(2, 7, executor).result().first_sample == 8
    # Only the last RECENT_SAMPLES are kept.
    for sample in range(11, 11 + RECENT_SAMPLES):
        hear(sample)
    assert monitor.collect(1, 0, executor).result().first_sample == 11
    # A chip started again: what came before is another run's.
    hear(3)
    assert monitor.collect(1, 0, executor).result().first_sample == 3
    assert not monitor.collect(1, 3, executor).done()
    executor.shutdown()
    monitor.destroy_node()


def test_the_sections_clients_live_on_a_participant_of_their_own(ros_context):
    # Beside the monitor's readers, their ~1000 reply readers slowed what the
    # participant takes in; on the orchestrator's node, its executor's wait set.
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.node import Node

    from mvm_orchestrator.graph import GraphClient, SectionClients
    structure = make_structure('mesh', 4)
    node = Node('orchestrator_clients_test', context=ros_context)
    monitor = MeshMonitor(structure, context=ros_context)
    sections = SectionClients()
    try:
        graph = GraphClient(node, structure, monitor, ReentrantCallbackGroup(), sections)
        assert sections.context is not ros_context
        # set_target and change_state up front; get_state and set_power when first used.
        assert len(list(sections.clients)) == 2 * len(structure.all_section_ids)
        section = structure.all_section_ids[0]
        assert graph._set_power[section] is graph._set_power[section]
        assert len(list(sections.clients)) == 2 * len(structure.all_section_ids) + 1
        assert len(list(node.clients)) == 3   # the chip's: input, laser, parameters
        assert not list(monitor.clients)
    finally:
        sections.close()
        monitor.destroy_node()
        node.destroy_node()
