"""The README's tables of the graph's endpoints against a running 4x4 graph with its orchestrator.

Every topic and service the chip and the controllers offer (ROS's own
parameter, lifecycle and logging endpoints and hidden names aside) must be
a row of the table under "## The ROS 2 graph", with its type, and every row must be in
the graph; the orchestrator's topics, services and action likewise in the
table under "## The orchestrator": the tables are checked against the code,
not kept by hand alone.
"""

from __future__ import annotations

from pathlib import Path
import re
import time

import pytest

from graph_harness import mvm_config, running_graph

pytestmark = pytest.mark.ros

README = Path(__file__).resolve().parent.parent / 'README.md'
ROW = re.compile(r'^\| `(?P<name>/[^`]+)` \| `(?P<type>[^`]+)`(?P<service> \(service\))? \|')
# ROS's own endpoints of every node, and lifecycle's: not the project's to document.
ROS_OWN = re.compile(
    r'/(rosout|parameter_events|describe_parameters|get_parameters|get_parameter_types|'
    r'list_parameters|set_parameters|set_parameters_atomically|get_type_description|'
    r'get_state|get_available_states|get_available_transitions|get_transition_graph|'
    r'transition_event)$')
SECTIONS = 15
ORCHESTRATOR = '/orchestrator/'
ORCHESTRATOR_ROW = re.compile(r'^\| `(?P<name>/orchestrator/[^`]+)` \| '
                              r'`[a-z_]+/(?P<kind>msg|srv|action)/(?P<type>[^`]+)` \|')


def _section(start: str, end: str) -> str:
    text = README.read_text()
    return text[text.index(start):text.index(end)]


def readme_rows() -> list[tuple[re.Pattern, str, bool]]:
    """Return (name pattern, short type, is a service) for each row of the graph table."""
    section = _section('## The ROS 2 graph', '## The orchestrator')
    rows = []
    for line in section.splitlines():
        match = ROW.match(line)
        if match:
            pattern = re.sub(r'<[a-z_]+>', '[A-Za-z0-9_]+', re.escape(match['name']))
            rows.append((re.compile(f'^{pattern}$'), match['type'].split('/')[-1],
                         bool(match['service'])))
    return rows


def _short(type_name: str) -> str:
    return type_name.split('/')[-1]


def orchestrator_rows() -> set[tuple[str, str, str]]:
    """Return (name, kind, short type) for each row of the orchestrator's table."""
    section = _section('## The orchestrator', '## The command-line tools')
    return {(m['name'], m['kind'], m['type'])
            for m in map(ORCHESTRATOR_ROW.match, section.splitlines()) if m}


def _settled_endpoints(node) -> set[tuple[str, str, bool]]:
    """Wait until every section, the chip's clock and the orchestrator show, then 2 s unchanged."""
    def found() -> set[tuple[str, str, bool]]:
        topics = {(n, _short(t[0]), False) for n, t in node.get_topic_names_and_types()}
        services = {(n, _short(t[0]), True) for n, t in node.get_service_names_and_types()}
        # Hidden names (a part starting with _, as the recorder's drain marker) are
        # not the interface: ros2 topic list leaves them out too.
        return {e for e in topics | services
                if not ROS_OWN.search(e[0]) and '/_' not in e[0]}

    deadline = time.monotonic() + 120
    last, since = found(), time.monotonic()
    while time.monotonic() < deadline:
        now = found()
        if now != last:
            last, since = now, time.monotonic()
        states = sum(1 for n, _, _ in now if n.endswith('/state'))
        if (states == SECTIONS and ('/clock', 'Clock', False) in now
                and ('/orchestrator/verify', 'Verify', True) in now):
            if time.monotonic() - since > 2.0:
                return now
        time.sleep(0.1)  # the poll interval of a graph query
    raise AssertionError(f'the graph did not come up: {sorted(last)}')


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    """Return the graph's (name, type, is a service) and its actions (name, type)."""
    import rclpy
    from rclpy.action import get_action_names_and_types
    folder = tmp_path_factory.mktemp('readme_graph')
    with running_graph(mvm_config('mesh4_mvm', folder), folder):
        context = rclpy.Context()
        rclpy.init(context=context)
        node = rclpy.create_node('readme_graph_observer', context=context)
        try:
            endpoints = _settled_endpoints(node)
            actions = {(n, _short(t[0])) for n, t in get_action_names_and_types(node)}
            return endpoints, actions
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=context)


@pytest.fixture(scope='module')
def endpoints(graph):
    """Return the chip's and the controllers' (name, type, is a service)."""
    return {e for e in graph[0] if not e[0].startswith(ORCHESTRATOR)}


def test_every_endpoint_of_the_graph_is_a_row_of_the_readme(endpoints):
    rows = readme_rows()
    assert len(rows) >= 15, 'the README table was not found'
    missing = [e for e in sorted(endpoints)
               if not any(p.match(e[0]) and t == e[1] and s == e[2] for p, t, s in rows)]
    assert not missing, f'not in the README table (name, type, service): {missing}'


def test_every_row_of_the_readme_is_in_the_graph(endpoints):
    absent = [p.pattern for p, t, s in readme_rows()
              if not any(p.match(n) and t == et and s == es for n, et, es in endpoints)]
    assert not absent, f'README rows with no such endpoint in a 4x4 graph: {absent}'


def test_the_orchestrator_table_is_what_the_orchestrator_offers(graph):
    endpoints, actions = graph
    offered = {(name, 'srv' if service else 'msg', kind) for name, kind, service in endpoints
               if name.startswith(ORCHESTRATOR)}
    offered |= {(name, 'action', kind) for name, kind in actions if name.startswith(ORCHESTRATOR)}
    rows = orchestrator_rows()
    assert len(offered) >= 6, f'the orchestrator did not come up: {offered}'
    assert offered - rows == set(), 'not in the README orchestrator table'
    assert rows - offered == set(), 'README orchestrator rows the orchestrator does not offer'
