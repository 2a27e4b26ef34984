"""
Tests of the chip simulator node's lockstep: the protocol, timeouts, held sections, repeatability.

Every test runs the node in a private context on an explicit executor driven
by ``spin_once(timeout_sec=...)``; a test-side fake controller answers the
lockstep samples the way section controllers do, and an observer node
records what the chip publishes (``chip_graph.py``). Every wait has a deadline.
Services, parameters and the executable are in ``test_chip_services.py``.
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
from photonic_interfaces.msg import HeaterCommand, Photocurrents
from photonic_mesh.structure import make_structure
from photonic_ros import names, qos
import pytest
import rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from chip_graph import (FakeController, NOMINAL_RESISTANCE_OHM, Observer, PAPER_VOLTAGES,
                        stamp_ns, unitary_of)


def test_lockstep_paper_chip_steps_only_when_every_section_answered(graph):
    structure = make_structure('paper')
    observer = graph.add(Observer(graph.context, structure))
    controller = graph.add(FakeController(graph.context, structure, PAPER_VOLTAGES,
                                          auto=False))
    chip = graph.chip(chip='paper', dark_samples=2, sample_rate_hz=1000.0,
                      lockstep_timeout_s=10.0, startup_timeout_s=10.0, max_samples=8)
    assert graph.until(lambda: controller.latest() == 0 and observer.has_sample(0))
    assert not graph.until(lambda: observer.latest() >= 1, timeout_s=0.3)
    controller.answer('gen_r0_psi', 0)
    controller.answer('mzi_c0_r0_phi', 0)
    assert not graph.until(lambda: observer.latest() >= 1, timeout_s=0.3)
    controller.answer('mzi_c0_r0_theta', 0)
    assert graph.until(lambda: controller.latest() == 1)
    controller.auto = True
    controller.answer_all(1)
    assert graph.until(lambda: observer.has_sample(7) and len(observer.clock) == 8)
    assert chip.samples_stepped == 8 and chip.lockstep_timeouts == 0

    # /clock advances by 1 / sample_rate_hz and stamps every sample's readings.
    assert [stamp_ns(m.clock) for m in observer.clock] == [k * 10 ** 6 for k in range(8)]
    # One message a sample with every detector's current, in the latched layout's order.
    assert [list(m.detector_ids) for m in observer.layouts] == [list(structure.detector_ids)]
    messages = observer.photocurrents
    assert [m.sample for m in messages] == list(range(8))
    assert all(len(m.currents_a) == len(structure.detector_ids) for m in messages)
    assert [stamp_ns(m.header.stamp) for m in messages] == [k * 10 ** 6 for k in range(8)]
    for group in ('gen_r0', 'mzi_c0_r0'):
        messages = observer.readings[group]
        assert [m.laser_on for m in messages] == [False, False] + [True] * 6
        # Dark samples read about 30 pA, lit ones nA.
        assert all(max(m.currents_a) < 1e-10 for m in messages[:2])
    assert all(sum(m.currents_a) > 1e-9 for m in observer.readings['gen_r0'][2:])
    receivers = observer.receivers
    assert [list(m.receiver_ids) for m in receivers] == [['rx_r0']] * 8
    assert all(len(m.g_plus_a) == len(m.g_minus_a) == len(m.h_plus_a) == len(m.h_minus_a) == 1
               for m in receivers)

    # Ground truth: a passive matrix (the paper profile's losses: singular
    # values just below 1); sample 0 has the initial 0 V, later ones the answers.
    for truth in observer.truth:
        singular = np.linalg.svd(unitary_of(truth), compute_uv=False)
        assert np.all((singular > 0.9) & (singular <= 1 + 1e-12)), singular
        assert list(truth.heater_ids) == list(PAPER_VOLTAGES)
    assert list(observer.truth_of(0).heater_powers_w) == [0.0, 0.0, 0.0]
    for truth in observer.truth[1:]:
        expected = [v ** 2 / NOMINAL_RESISTANCE_OHM for v in PAPER_VOLTAGES.values()]
        assert np.allclose(truth.heater_powers_w, expected, rtol=0.3)

    # Commands for a future sample are errors; bad voltages are rejected.
    controller.answer('gen_r0_psi', 100)
    controller.answer('mzi_c0_r0_phi', 7, voltage=math.nan)
    controller.answer('mzi_c0_r0_theta', 7, voltage=-1.0)
    controller.answer('mzi_c0_r0_theta', 7, voltage=20.0)   # above the paper driver's 10 V
    controller.answer('gen_r0_psi', 0)                       # older than its last: stale
    commands = chip._commands
    assert graph.until(lambda: (commands.future, commands.rejected, commands.stale) == (1, 3, 1))


def test_lockstep_without_answers_waits_for_the_timeout_and_counts_it(graph):
    structure = make_structure('paper')
    observer = graph.add(Observer(graph.context, structure))
    created_s = time.monotonic()
    chip = graph.chip(chip='paper', lockstep_timeout_s=0.05, startup_timeout_s=0.3,
                      max_samples=4)
    assert graph.until(lambda: observer.has_sample(3))
    # Nobody connected: sample 0 waited for startup_timeout_s, sample 1 for the timeout
    # (a reading arrives after it was published, so these are lower bounds). At that
    # timeout no section had a command publisher: all are held, and not waited for.
    assert observer.received_s[0] - created_s >= 0.3
    assert observer.received_s[-1] - created_s >= 0.3 + 0.05
    assert chip.lockstep_timeouts == 1 and chip.samples_stepped == 4

    def timeouts_reported():
        for array in observer.diagnostics:
            values = {kv.key: kv.value for kv in array.status[0].values}
            if values['lockstep timeouts'] == '1':
                assert array.status[0].level == DiagnosticStatus.WARN
                assert 'mzi_c0_r0_theta' in values['missing sections']
                assert 'mzi_c0_r0_theta' in values['holding sections']
                assert '3 sections held' in array.status[0].message
                return True
        return False

    assert graph.until(timeouts_reported, timeout_s=3.0)


def test_a_silent_or_gone_section_is_held_and_the_others_step_at_full_speed(graph):
    """Issue 18 item 4: one lost section slowed the mesh to a sample per timeout."""
    structure = make_structure('paper')
    observer = graph.add(Observer(graph.context, structure))
    controller = graph.add(FakeController(graph.context, structure, PAPER_VOLTAGES))
    chip = graph.chip(chip='paper', lockstep_timeout_s=0.5, hold_after_silence_s=0.9)
    assert graph.until(lambda: observer.latest() >= 5)
    # theta's node still publishes but stops answering: held at the timeout after
    # 0.9 s of silence, the second.
    silent = 'mzi_c0_r0_theta'
    controller.silent.add(silent)
    start = chip.samples_stepped
    assert graph.until(lambda: silent in chip._book.holding, timeout_s=5.0)
    assert chip.lockstep_timeouts == 2
    held_at = chip.samples_stepped
    assert graph.until(lambda: chip.samples_stepped >= held_at + 50, timeout_s=5.0)
    assert chip.lockstep_timeouts == 2      # 50 samples without another timeout
    assert held_at - start <= 3
    # It answers again: waited for from the next sample.
    controller.answer(silent, chip._book.sample)
    assert graph.until(lambda: silent not in chip._book.holding)
    # A section whose publisher is destroyed is held at the first timeout.
    controller.destroy_publisher(controller.publishers_.pop(silent))
    timeouts = chip.lockstep_timeouts
    assert graph.until(lambda: silent in chip._book.holding, timeout_s=5.0)
    assert chip.lockstep_timeouts == timeouts + 1


def test_a_stray_writer_of_a_sections_commands_is_named_in_diagnostics(graph):
    """Issue 18 item 2: a stray's 20 V moved a heater while the chip said nothing."""
    chip = graph.chip(chip='paper', startup_timeout_s=0.0, max_samples=1)
    topic = names.heater_command('mzi_c0_r0_theta')
    own = graph.add(Node('mzi_c0_r0_theta', namespace=names.MESH_NAMESPACE,
                         context=graph.context))
    own.create_publisher(HeaterCommand, topic, qos.LOCKSTEP)
    assert graph.until(lambda: chip._command_subscriptions['mzi_c0_r0_theta']
                       .get_publisher_count() == 1)
    assert chip.report().stray_writers == ()       # the section's own node
    stray = graph.add(Node('intruder', context=graph.context))
    stray.create_publisher(HeaterCommand, topic, qos.LOCKSTEP)
    assert graph.until(lambda: chip.report().stray_writers == ('mzi_c0_r0_theta: /intruder',))
    status = chip.report().status()
    assert status.level == DiagnosticStatus.WARN and '1 stray command writers' in status.message


@pytest.fixture
def other_process():
    """Yield a node maker on a second context: a participant, as another process has."""
    context = rclpy.Context()
    rclpy.init(context=context)
    nodes = []
    yield lambda name: nodes.append(Node(name, context=context)) or nodes[-1]
    for node in nodes:
        node.destroy_node()
    context.try_shutdown()


def test_other_readers_of_the_photocurrents_do_not_stand_in_for_a_sections(
        graph, other_process):
    """A recorder or the orchestrator reading the chip does not make the chip start early."""
    structure = make_structure('paper')
    others = other_process('other_reader')  # its subscriptions need no spinning
    for _ in PAPER_VOLTAGES:  # as many subscriptions as there are sections
        others.create_subscription(Photocurrents, names.PHOTOCURRENTS, lambda message: None,
                                   qos.LOCKSTEP)
    controller = graph.add(FakeController(graph.context, structure, PAPER_VOLTAGES,
                                          read=False))
    chip = graph.chip(chip='paper', lockstep_timeout_s=10.0, startup_timeout_s=10.0,
                      max_samples=5)
    writer = next(p for p in chip.publishers if p.topic_name == names.PHOTOCURRENTS)
    assert graph.until(lambda: writer.get_subscription_count() == len(PAPER_VOLTAGES)
                       and not chip.unconnected()[0])
    assert not graph.until(lambda: chip.samples_stepped > 0, timeout_s=1.0)
    assert chip.unconnected() == ((), (names.PHOTOCURRENTS,))
    controller.read_chip()
    assert graph.until(lambda: chip.samples_stepped == 5)
    assert chip.lockstep_timeouts == 0


def test_the_ground_truth_comes_every_truth_every_samples_and_for_the_last(graph):
    structure = make_structure('paper')
    observer = graph.add(Observer(graph.context, structure))
    graph.add(FakeController(graph.context, structure, PAPER_VOLTAGES))
    chip = graph.chip(chip='paper', lockstep_timeout_s=10.0, startup_timeout_s=10.0,
                      max_samples=10, truth_every=4, wait_for_observers=1)
    assert graph.until(lambda: observer.has_sample(9) and len(observer.truth) == 4)
    assert [m.sample for m in observer.truth] == [0, 4, 8, 9]
    assert chip.samples_stepped == 10


def test_a_commander_the_graph_does_not_show_yet_is_waited_for(graph, monkeypatch):
    """The subscription can match a publisher before the graph lists it: ask again later."""
    structure = make_structure('paper')
    graph.add(FakeController(graph.context, structure, PAPER_VOLTAGES))
    chip = graph.chip(chip='paper', lockstep_timeout_s=10.0, startup_timeout_s=60.0,
                      max_samples=5)
    graph_info = chip.get_publishers_info_by_topic
    listed = False
    monkeypatch.setattr(chip, 'get_publishers_info_by_topic',
                        lambda topic: graph_info(topic) if listed else [])
    assert not graph.until(lambda: chip.samples_stepped > 0, timeout_s=1.0)
    assert chip.unconnected() == ((), (names.PHOTOCURRENTS,))
    listed = True
    assert graph.until(lambda: chip.samples_stepped == 5)


def test_lockstep_with_no_expected_sections_steps_without_waiting(graph):
    chip = graph.chip(chip='paper', expected_sections=[], startup_timeout_s=0.5,
                      lockstep_timeout_s=60.0, max_samples=50)
    assert graph.until(lambda: chip.samples_stepped == 50, timeout_s=5.0)
    assert chip.lockstep_timeouts == 0 and chip.unconnected() == ((), ())


def test_recorder_window_holds_the_chip_until_the_recorder_reports_it_caught_up(graph):
    """With recorder_window W the chip publishes k + 1 only once /chip/recorded >= t_(k - W)."""
    from builtin_interfaces.msg import Time
    structure = make_structure('paper')
    observer = graph.add(Observer(graph.context, structure))
    graph.add(FakeController(graph.context, structure, PAPER_VOLTAGES))
    recorder = graph.add(Node('fake_recorder', context=graph.context))
    recorded = recorder.create_publisher(Clock, names.RECORDED, qos.NEWEST)
    chip = graph.chip(chip='paper', recorder_window=3, lockstep_timeout_s=0.05,
                      startup_timeout_s=10.0, max_samples=20)
    # Nothing recorded: samples 0..3, then the chip waits (the lockstep timeout does
    # not step it, and it is no lockstep timeout: every section answered).
    assert graph.until(lambda: observer.has_sample(3))
    assert not graph.until(lambda: observer.latest() > 3, timeout_s=0.5)
    assert graph.until(lambda: recorded.get_subscription_count() == 1)
    recorded.publish(Clock(clock=Time(nanosec=2 * 10 ** 6)))  # t_2 at 1 kHz
    assert graph.until(lambda: observer.has_sample(6))
    assert not graph.until(lambda: observer.latest() > 6, timeout_s=0.5)
    recorded.publish(Clock(clock=Time(nanosec=16 * 10 ** 6)))
    assert graph.until(lambda: chip.samples_stepped == 20)
    assert chip.lockstep_timeouts == 0


def test_a_stopping_chip_steps_no_more_and_waits_until_the_recorder_holds_its_last_sample(
        graph):
    """What runner.finish asks of the chip on Ctrl-C: shutdown_pending, until None."""
    from builtin_interfaces.msg import Time
    structure = make_structure('paper')
    observer = graph.add(Observer(graph.context, structure))
    graph.add(FakeController(graph.context, structure, PAPER_VOLTAGES))
    recorder = graph.add(Node('fake_recorder', context=graph.context))
    recorded = recorder.create_publisher(Clock, names.RECORDED, qos.NEWEST)
    chip = graph.chip(chip='paper', lockstep_timeout_s=0.05, startup_timeout_s=10.0)
    assert graph.until(lambda: observer.has_sample(5))
    assert graph.until(lambda: chip.count_publishers(names.RECORDED) == 1)
    pending = chip.shutdown_pending()
    last = chip.samples_stepped - 1
    assert pending == ('the recorder holds every lockstep topic up to sample -1, not yet to '
                       f'the last sample {last}')
    assert not graph.until(lambda: observer.latest() > last, timeout_s=0.5)
    recorded.publish(Clock(clock=Time(nanosec=(last - 1) * 10 ** 6)))  # t_(last - 1), 1 kHz
    assert graph.until(lambda: chip.shutdown_pending() != pending)
    assert f'up to sample {last - 1},' in chip.shutdown_pending()
    recorded.publish(Clock(clock=Time(nanosec=last * 10 ** 6)))
    assert graph.until(lambda: chip.shutdown_pending() is None)
    assert chip.samples_stepped == last + 1 and observer.latest() == last


def test_a_stopping_chip_without_a_recorder_has_nothing_pending(graph):
    structure = make_structure('paper')
    observer = graph.add(Observer(graph.context, structure))
    graph.add(FakeController(graph.context, structure, PAPER_VOLTAGES))
    chip = graph.chip(chip='paper', lockstep_timeout_s=0.05, startup_timeout_s=10.0)
    assert graph.until(lambda: observer.has_sample(2))
    assert chip.shutdown_pending() is None
    stepped = chip.samples_stepped
    assert not graph.until(lambda: chip.samples_stepped > stepped, timeout_s=0.3)


def _run_mesh(graph, seed, samples=6):
    structure = make_structure('mesh', 4)
    voltages = {s: 1.0 + 0.5 * i for i, s in enumerate(structure.all_section_ids)}
    observer = graph.add(Observer(graph.context, structure))
    graph.add(FakeController(graph.context, structure, voltages))
    chip = graph.chip(chip='mesh', n_modes=4, seed=seed, noise_profile='paper', dark_samples=2,
                      lockstep_timeout_s=10.0, startup_timeout_s=10.0, max_samples=samples)
    assert graph.until(lambda: observer.has_sample(samples - 1))
    assert chip.lockstep_timeouts == 0
    currents = {k: [list(observer.reading_of(g, k).currents_a) for g in observer.groups]
                + [list(observer.receivers[k].g_plus_a)] for k in range(samples)}
    graph.remove_all()
    return currents


def test_lockstep_runs_with_the_same_seed_repeat_bit_for_bit(graph):
    first = _run_mesh(graph, seed=7)
    second = _run_mesh(graph, seed=7)
    other = _run_mesh(graph, seed=8)
    assert first == second
    assert first != other
