"""Tests of the section controller's lifecycle transitions and the ``hosted`` executable.

The node runs against ``controller_graph.FakePaperChip`` as in
``test_section_controller.py``. Every wait has a deadline; nodes and
executors are destroyed after each test.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from photonic_interfaces.msg import Photocurrents, SectionConfig, SectionState
from photonic_interfaces.srv import SetPower
from photonic_ros import names, qos
from photonic_ros.runner import make_executor
import pytest
import rclpy
from rclpy.lifecycle import TransitionCallbackReturn
from section_controller_node.hosted import (build_parser, make_section_controllers,
                                            section_ids)
from section_controller_node.section_controller import SectionController

from controller_graph import (PACKAGE_ROOT, PAPER_TARGETS, FakePaperChip, call)


def test_unconfigured_node_does_not_answer(graph_factory):
    graph = graph_factory(targets={'mzi_c0_r0_theta': (0.6836, 1)}, configure=False)
    publisher = graph.chip.publisher
    graph.spin(lambda: False, 0.3)
    assert publisher.get_subscription_count() == 0
    sample = graph.chip.publish_next()
    graph.spin(lambda: sample in graph.chip.commands, 0.3)
    assert graph.chip.commands == {}
    assert graph.controllers['mzi_c0_r0_theta'].lifecycle_state == 'unconfigured'


def test_configure_with_an_unknown_section_fails_cleanly(ros_context):
    node = SectionController('mzi_c7_r0_phi', context=ros_context)
    try:
        publishers = len(list(node.publishers))
        for _ in range(2):
            assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
            assert node.lifecycle_state == 'unconfigured'
        assert len(list(node.publishers)) == publishers
        assert list(node.subscriptions) == []
    finally:
        node.destroy_node()


def test_cleanup_destroys_what_configure_created_and_reconfigure_works(graph_factory):
    graph = graph_factory(targets={'mzi_c0_r0_theta': (0.6836, 1)})
    node = graph.controllers['mzi_c0_r0_theta']
    graph.chip.step()
    publishers = len(list(node.publishers))
    assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
    assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
    assert list(node.subscriptions) == []
    assert len(list(node.publishers)) == publishers - 4
    assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    graph.chip.wait_for_controllers()
    # The command in force after cleanup is the one it last commanded.
    last = graph.chip.commands[graph.chip.sample]['mzi_c0_r0_theta']
    assert graph.chip.step()['mzi_c0_r0_theta'].voltage_v == pytest.approx(last.voltage_v)


def test_callbacks_queued_before_a_cleanup_do_nothing_after_it(graph_factory):
    """Issue 18 item 1: a reading taken after cleanup crashed the hosted process."""
    graph = graph_factory(targets={'mzi_c0_r0_theta': (0.6836, 1)})
    node = graph.controllers['mzi_c0_r0_theta']
    graph.chip.step()
    assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
    assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
    node._on_photocurrents(Photocurrents(sample=graph.chip.sample + 1))
    node._publish_diagnostics()
    response = node._on_set_power(SetPower.Request(power_w=0.01), SetPower.Response())
    assert not response.success and 'not configured' in response.message
    assert node._samples_answered == 0   # nothing answered, nothing published
    assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS


def test_a_section_reads_the_chip_once_its_state_has_the_observers_it_waits_for(graph_factory):
    # The graph's listener is one subscriber of ~/state; the node waits for two.
    graph = graph_factory(targets={'mzi_c0_r0_theta': (0.6836, 1)}, configure=False,
                          wait_for_observers=2)
    node = graph.controllers['mzi_c0_r0_theta']
    assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
    state_publisher = next(p for p in node.publishers if p.topic_name.endswith('/state'))
    assert graph.spin(lambda: state_publisher.get_subscription_count() == 1, 10.0)
    assert not graph.spin(lambda: bool(list(node.subscriptions)), 1.0), \
        'it read the chip with one of two observers'
    observer = rclpy.create_node('observer', context=graph.context)
    graph.executor.add_node(observer)
    graph.listener_nodes.append(observer)
    first = []
    observer.create_subscription(SectionState, names.section_state('mzi_c0_r0_theta'),
                                 first.append, qos.TELEMETRY)
    graph.chip.wait_for_controllers()
    graph.chip.step()
    assert graph.spin(lambda: bool(first), 5.0)
    assert first[0].sample == 0


def test_a_section_reads_the_chip_after_startup_timeout_s_without_its_observers(
        graph_factory):
    graph = graph_factory(targets={'mzi_c0_r0_theta': (0.6836, 1)}, configure=False,
                          wait_for_observers=5, startup_timeout_s=0.5)
    node = graph.controllers['mzi_c0_r0_theta']
    assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert list(node.subscriptions) == []
    graph.chip.wait_for_controllers()
    assert graph.chip.step()['mzi_c0_r0_theta'].sample == 0


def test_invalid_transition_id_is_rejected_and_the_node_keeps_working(graph_factory):
    graph = graph_factory(targets={'mzi_c0_r0_theta': (0.6836, 1)}, activate=False)
    node_name = names.section_node('mzi_c0_r0_theta')
    change = graph.listener.create_client(ChangeState, f'{node_name}/change_state')
    get = graph.listener.create_client(GetState, f'{node_name}/get_state')
    for transition in (Transition(id=99), Transition(id=Transition.TRANSITION_CONFIGURE)):
        assert not call(graph, change, ChangeState.Request(transition=transition)).success
        assert call(graph, get, GetState.Request()).current_state.label == 'inactive'
    assert not call(graph, change, ChangeState.Request(
        transition=Transition(label='no_such_transition'))).success
    assert graph.chip.step()['mzi_c0_r0_theta'].active is False
    assert call(graph, change, ChangeState.Request(
        transition=Transition(id=Transition.TRANSITION_ACTIVATE))).success
    assert call(graph, get, GetState.Request()).current_state.label == 'active'
    assert graph.chip.step()['mzi_c0_r0_theta'].active is True


# --- hosted ----------------------------------------------------------------------------

def test_hosted_factory_creates_one_node_per_section(ros_context):
    nodes = make_section_controllers('mesh', 4, 'clements', context=ros_context)
    try:
        expected = [f'mzi_c{c}_r{r}_{k}' for c, r in
                    [(0, 0), (0, 2), (1, 1), (2, 0), (2, 2), (3, 1)] for k in ('phi', 'theta')]
        expected += [f'out_r{m}_delta' for m in (1, 2, 3)]  # the output screen's loops
        assert sorted(node.get_name() for node in nodes) == sorted(expected)
        for node in nodes:
            assert node.get_namespace() == names.MESH_NAMESPACE
            assert node.get_parameter('section_id').value == node.get_name()
            assert node.get_parameter('chip').value == 'mesh'
            assert node.get_parameter('n_modes').value == 4
            assert node.lifecycle_state == 'unconfigured'
    finally:
        for node in nodes:
            node.destroy_node()
    nodes = make_section_controllers('paper', 2, 'clements', sections=['mzi_c0_r0_phi'],
                                     autostart=True, context=ros_context)
    try:
        assert [node.get_fully_qualified_name() for node in nodes] == ['/mesh/mzi_c0_r0_phi']
        assert nodes[0].lifecycle_state == 'active'
    finally:
        for node in nodes:
            node.destroy_node()
    with pytest.raises(ValueError, match='no section'):
        section_ids('paper', 2, 'clements', ['mzi_c1_r0_phi'])


@pytest.mark.ros
def test_hosted_arguments_and_parameter_file_per_node():
    options = build_parser().parse_args(['--chip', 'mesh', '--n-modes', '8', '--topology',
                                         'reck', '--sections', 'a,b', '--autostart'])
    assert (options.chip, options.n_modes, options.topology, options.sections,
            options.autostart) == ('mesh', 8, 'reck', 'a,b', True)
    context = rclpy.Context()
    params_file = PACKAGE_ROOT / 'config' / 'controllers.yaml'
    rclpy.init(context=context, args=['hosted', '--ros-args', '--params-file',
                                      str(params_file), '-p', 'lock_samples:=7'])
    try:
        nodes = make_section_controllers('paper', 2, 'clements', context=context)
        try:
            values = {node.get_name(): (node.get_parameter('target_pr').value,
                                        node.get_parameter('lock_samples').value,
                                        node.get_parameter('use_sim_time').value)
                      for node in nodes}
        finally:
            for node in nodes:
                node.destroy_node()
    finally:
        context.try_shutdown()
    assert values == {'gen_r0_psi': (0.5, 7, True), 'mzi_c0_r0_phi': (0.2061, 7, True),
                      'mzi_c0_r0_theta': (0.6836, 7, True)}


@pytest.mark.parametrize('executable, arguments, sections', [
    ('hosted', ['--chip', 'paper', '--autostart', '--ros-args', '--params-file',
                str(PACKAGE_ROOT / 'config' / 'controllers.yaml')], PAPER_TARGETS),
    ('section_controller', ['--ros-args', '-r', '__node:=mzi_c0_r0_phi', '-r', '__ns:=/mesh',
                            '-p', 'chip:=paper', '-p', 'autostart:=true', '-p',
                            'target_pr:=0.2061'], ['mzi_c0_r0_phi']),
], ids=['hosted', 'section_controller'])
def test_executables_start_their_sections_and_stop_on_sigint(
        ros_context, spin_until, fastdds_shm_cleanup, executable, arguments, sections):
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix('section_controller_node')) / 'lib' / \
        'section_controller_node' / executable
    assert path.exists(), path
    executor = make_executor('events', ros_context)
    chip = FakePaperChip(ros_context, executor, spin_until, sections, dark_samples=0)
    configs = {}
    for section_id in sections:
        chip.node.create_subscription(SectionConfig, names.section_config(section_id),
                                      lambda msg: configs.__setitem__(msg.section_id, msg),
                                      qos.LATCHED)
    process = subprocess.Popen([sys.executable, str(path), *arguments], env=dict(os.environ),
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        try:
            assert spin_until(executor, lambda: len(configs) == len(sections), 20.0, 0.05)
            assert {s: c.target_pr for s, c in configs.items()} == {
                s: PAPER_TARGETS[s][0] for s in sections}
            chip.wait_for_controllers(20.0)
            # The executable answers lockstep samples; every loop is closed soon after start.
            for _ in range(500):
                if all(command.active for command in chip.step().values()):
                    break
            else:
                raise AssertionError('the loops never closed')
        except AssertionError as error:
            process.kill()
            output, _ = process.communicate()
            raise AssertionError(f'{error}\n--- output of {executable} ---\n{output}') from None
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=10)
        assert process.returncode == 0, output
        assert output.count('activated (from inactive)') == len(sections), output
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
        executor.shutdown()
        chip.node.destroy_node()
