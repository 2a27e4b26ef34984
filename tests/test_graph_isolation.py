"""Graph ids (issue 18): two graphs on one domain never see each other.

Two ``photonic up paper_gate.yaml`` on one domain mixed (the second chip ran
at 1 sample/s, the first graph's phi wandered). With a graph id each runs in
a DDS partition of its own: the second locks beside the first, neither chip
hears a writer of the other, and a node outside both cannot reach a heater.
"""

import os
import subprocess
import time

import pytest
import yaml

from graph_harness import CONFIG_DIR, photonic, running_graph, up_until_locked
from photonic_interfaces.msg import HeaterCommand
from photonic_ros import names, qos

pytestmark = pytest.mark.ros

HEATER = names.heater_command('mzi_c0_r0_phi')
STRAY_WARNING = 'not the section writes its heater commands'


def _config(folder, graph_id):
    document = yaml.safe_load((CONFIG_DIR / 'paper_gate.yaml').read_text())
    document['graph_id'] = graph_id
    path = folder / f'{graph_id}.yaml'
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def _tool(*args, graph_id=None):
    """Run a ``photonic`` tool in the graph ``graph_id`` (None: the default partition)."""
    env = {k: v for k, v in os.environ.items() if k != 'PHOTONIC_GRAPH_ID'}
    if graph_id:
        env['PHOTONIC_GRAPH_ID'] = graph_id
    done = subprocess.run([photonic(), *args], env=env, capture_output=True, text=True,
                          timeout=60)
    return done.stdout + done.stderr


def test_two_graphs_on_one_domain_never_see_each_other(tmp_path, ros_context):
    from rclpy.node import Node
    folder = tmp_path / 'a'
    folder.mkdir()
    with running_graph(_config(tmp_path, 'labA'), folder):
        # Discovery is shared (every graph's topics are listed on the domain), data is not.
        deadline = time.monotonic() + 90
        heard = ''
        while 'sample:' not in heard and time.monotonic() < deadline:
            heard = _tool('topic', 'echo', names.GROUND_TRUTH, '--once', '--timeout', '5',
                          graph_id='labA')
        assert 'sample:' in heard, heard
        # The outside tool first discovers the topic (over 5 s under load), then hears none.
        outside = _tool('topic', 'echo', names.GROUND_TRUTH, '--once', '--timeout', '20')
        assert f'no message on {names.GROUND_TRUTH} within 20 s' in outside, outside
        # A node outside both graphs writes 20 V to a heater of A: nothing hears it.
        stray = Node('stray_writer', context=ros_context)
        try:
            publisher = stray.create_publisher(HeaterCommand, HEATER, qos.LOCKSTEP)
            publisher.publish(HeaterCommand(section_id='mzi_c0_r0_phi', voltage_v=20.0))
            # B, on the same domain and with the same topics, locks beside A.
            code, text_b = up_until_locked(_config(tmp_path, 'labB'), tmp_path / 'b.log', 120)
            assert code == 0 and 'locked after' in text_b, text_b[-3000:]
            assert 'graph id labB' in text_b
            assert publisher.get_subscription_count() == 0
        finally:
            stray.destroy_node()
    text_a = (folder / 'up.log').read_text()
    assert 'graph id labA' in text_a
    for text in (text_a, text_b):
        assert STRAY_WARNING not in text, text[-3000:]
