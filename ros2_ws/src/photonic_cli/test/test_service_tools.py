"""When ``photonic lifecycle`` may say at once that a node lacks its services.

And what ``photonic param|lifecycle`` say of a node that never answered.

A fake session and clock: no ROS graph needed.
"""

import types

import pytest

from photonic_cli import service_tools
from photonic_cli.service_tools import (_node_lacks_lifecycle, _node_missing,
                                        NODE_SETTLED_S, SERVICE_FAMILIES)

NODE = '/mesh/mzi_c0_r0_phi'


def _services(*kinds, drop=()):
    names = [f'{NODE}/{name}' for kind in kinds for name in SERVICE_FAMILIES[kind]]
    return [f'{NODE}/set_target'] + [n for n in names if n.rsplit('/', 1)[1] not in drop]


class _Graph:
    """What the node's services look like to the tool at each moment."""

    def __init__(self):
        self.now = 100.0
        self.services = []

    def get_service_names_and_types_by_node(self, base, namespace):
        assert f'{namespace}/{base}' == NODE
        return [(name, ['some/srv/Type']) for name in self.services]

    def get_node_names_and_namespaces(self):
        return [('mzi_c0_r0_phi', '/mesh')] if self.services else []


@pytest.fixture
def graph(monkeypatch):
    graph = _Graph()
    monkeypatch.setattr(service_tools.time, 'monotonic', lambda: graph.now)
    return graph


def _poll(graph, lacks, until_s, step_s=0.05):
    """Poll like Session.call does until ``until_s`` from now: the first refusal and when."""
    end = graph.now + until_s
    while graph.now < end:
        why = lacks()
        if why:
            return why, graph.now
        graph.now += step_s
    return None, graph.now


def _session(graph):
    return types.SimpleNamespace(node=graph, start=graph.now)


def test_a_plain_node_lacks_lifecycle_services_once_its_list_has_settled(graph):
    lacks = _node_lacks_lifecycle(_session(graph), NODE)
    graph.services = _services('parameter')
    start = graph.now
    why, when = _poll(graph, lacks, 10)
    assert why == f'node {NODE} has no lifecycle services'
    assert NODE_SETTLED_S <= when - start <= NODE_SETTLED_S + 0.1


def test_no_lifecycle_verdict_before_the_parameter_services_are_all_known(graph):
    lacks = _node_lacks_lifecycle(_session(graph), NODE)
    graph.services = _services('parameter', drop={'describe_parameters'})
    assert _poll(graph, lacks, 60)[0] is None
    graph.services = _services('parameter')
    assert _poll(graph, lacks, NODE_SETTLED_S + 0.1)[0] is not None


def test_a_node_slow_to_appear_is_given_as_long_again(graph):
    session = _session(graph)
    lacks = _node_lacks_lifecycle(session, NODE)
    assert _poll(graph, lacks, 4.0)[0] is None  # nothing known of the node for 4 s
    graph.services = _services('parameter')
    appeared = graph.now
    why, when = _poll(graph, lacks, 10)
    assert why == f'node {NODE} has no lifecycle services'
    assert when - appeared == pytest.approx(appeared - session.start, abs=0.1)


def test_every_change_of_the_list_starts_the_wait_again(graph):
    lacks = _node_lacks_lifecycle(_session(graph), NODE)
    graph.services = _services('parameter')
    assert _poll(graph, lacks, 0.8 * NODE_SETTLED_S)[0] is None
    graph.services = graph.services + [f'{NODE}/get_type_description']
    changed = graph.now
    why, when = _poll(graph, lacks, 10)
    assert why and NODE_SETTLED_S <= when - changed <= NODE_SETTLED_S + 0.1


@pytest.mark.parametrize('kind, services, said', [
    ('parameter', ('lifecycle',), 'has no parameter services (waited 5 s)'),
    ('parameter', ('parameter', 'lifecycle'),
     'did not answer on its parameter services (waited 5 s)'),
    ('lifecycle', ('parameter',), 'has no lifecycle services (waited 5 s)'),
    ('lifecycle', (), 'not found (waited 5 s)'),
])
def test_a_call_that_waited_out_its_timeout_says_what_the_graph_showed(
        graph, kind, services, said):
    # No early verdict on parameter services: a list without them is one still arriving.
    graph.services = _services(*services) if services else []
    assert _node_missing(_session(graph), NODE, kind, 5.0)() == f'node {NODE} {said}'
