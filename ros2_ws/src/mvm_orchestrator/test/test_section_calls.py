"""``GraphClient.set_active`` and ``set_targets`` on stand-in sections: who is called, and why."""

import asyncio
from types import SimpleNamespace

from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from photonic_interfaces.srv import SetTarget
import pytest

from mvm_orchestrator.errors import OrchestratorError
from mvm_orchestrator.graph import GraphClient

LABELS = {State.PRIMARY_STATE_ACTIVE: 'active', State.PRIMARY_STATE_INACTIVE: 'inactive'}


class SectionsStandIn:
    """What ``set_active`` uses of ``GraphClient``: the nodes' lifecycle and their last states.

    While the orchestrator waits, every node's next state arrives (unless ``silent``).
    """

    set_active = GraphClient.set_active
    set_targets = GraphClient.set_targets

    def __init__(self, nodes: dict[str, int], heard: dict[str, str]) -> None:
        self.nodes = dict(nodes)             # each node's lifecycle state id
        self.monitor = SimpleNamespace(states={s: SimpleNamespace(lifecycle_state=label)
                                               for s, label in heard.items()})
        self._get_state = {s: ('get', s) for s in nodes}
        self._change_state = {s: ('change', s) for s in nodes}
        self._set_target = {s: ('target', s) for s in nodes}
        self.targets: dict[str, tuple[float, int]] = {}
        self.given: dict[str, tuple[float, int]] = {}     # each node's target
        self.asked: list[str] = []
        self.changed: list[str] = []
        self.refuse = ''
        self.silent = False

    def param(self, name: str) -> float:
        return 1.0

    async def _gather(self, calls):
        return [await call for call in calls]

    async def _call(self, client, request, what: str, retry: bool = True):
        kind, section = client
        if kind == 'target':
            self.changed.append(section)
            self.given[section] = (request.target_pr, request.slope)
            return SetTarget.Response(success=section != self.refuse, message='out of range')
        if kind == 'get':
            self.asked.append(section)
            return GetState.Response(current_state=State(id=self.nodes[section]))
        self.changed.append(section)
        if section == self.refuse:
            return ChangeState.Response(success=False)
        self.nodes[section] = (State.PRIMARY_STATE_ACTIVE
                               if request.transition.id == Transition.TRANSITION_ACTIVATE
                               else State.PRIMARY_STATE_INACTIVE)
        return ChangeState.Response(success=True)

    async def until(self, predicate, timeout_s: float, what: str) -> None:
        if not self.silent:
            for s, state in self.nodes.items():
                pr, slope = self.given.get(s, (0.0, 1))
                self.monitor.states[s] = SimpleNamespace(lifecycle_state=LABELS[state],
                                                         target_pr=pr, slope=slope)
        if not predicate():
            raise TimeoutError(what)


ACTIVE, INACTIVE = State.PRIMARY_STATE_ACTIVE, State.PRIMARY_STATE_INACTIVE


def test_only_sections_not_heard_in_the_state_wanted_are_asked_and_changed():
    # a: heard inactive. b: heard active, is active. c: never heard, is inactive.
    # d: heard active, but deactivated since (its state lags): asked, left alone.
    graph = SectionsStandIn({'a': INACTIVE, 'b': ACTIVE, 'c': INACTIVE, 'd': INACTIVE},
                            {'a': 'inactive', 'b': 'active', 'd': 'active'})
    asyncio.run(graph.set_active(('a', 'b', 'c', 'd'), False))
    assert graph.asked == ['b', 'c', 'd']
    assert graph.changed == ['b']
    assert set(graph.nodes.values()) == {INACTIVE}


def test_a_second_call_for_the_same_state_asks_nobody():
    graph = SectionsStandIn({'a': INACTIVE, 'b': INACTIVE}, {})
    asyncio.run(graph.set_active(('a', 'b'), True))
    assert graph.asked == ['a', 'b'] and graph.changed == ['a', 'b']
    graph.asked, graph.changed = [], []
    asyncio.run(graph.set_active(('a', 'b'), True))
    assert graph.asked == [] and graph.changed == []


def test_a_refused_transition_is_an_error_naming_the_section():
    graph = SectionsStandIn({'a': ACTIVE, 'b': ACTIVE}, {})
    graph.refuse = 'b'
    with pytest.raises(OrchestratorError, match='b did not deactivate'):
        asyncio.run(graph.set_active(('a', 'b'), False))


def test_a_change_no_state_confirms_times_out():
    graph = SectionsStandIn({'a': ACTIVE}, {'a': 'active'})
    graph.silent = True    # the node's state never comes
    with pytest.raises(TimeoutError, match='report the lifecycle change'):
        asyncio.run(graph.set_active(('a',), False))
    assert graph.changed == ['a']


def test_a_target_given_and_reported_is_not_sent_again():
    graph = SectionsStandIn({'a': ACTIVE, 'b': ACTIVE}, {})
    asyncio.run(graph.set_targets({'a': (0.3, 1), 'b': (0.6, -1)}))
    assert graph.changed == ['a', 'b']
    asyncio.run(graph.until(lambda: True, 1.0, 'the next states'))
    graph.changed = []
    asyncio.run(graph.set_targets({'a': (0.3, 1), 'b': (0.7, -1)}))
    assert graph.changed == ['b'] and graph.targets == {'a': (0.3, 1), 'b': (0.7, -1)}
    # Not yet reported (b's state still says 0.6): the old target is sent again.
    graph.changed = []
    asyncio.run(graph.set_targets({'b': (0.6, -1)}))
    assert graph.changed == ['b']
    # A node that lost its target (restarted) reports another one: it is sent again.
    asyncio.run(graph.until(lambda: True, 1.0, 'the next states'))
    graph.given['a'] = (0.0, 1)
    asyncio.run(graph.until(lambda: True, 1.0, 'the next states'))
    graph.changed = []
    asyncio.run(graph.set_targets({'a': (0.3, 1), 'b': (0.6, -1)}))
    assert graph.changed == ['a']


def test_a_refused_target_is_an_error_and_not_taken_as_given():
    graph = SectionsStandIn({'a': ACTIVE, 'b': ACTIVE}, {})
    graph.refuse = 'b'
    with pytest.raises(OrchestratorError, match='b refused its target: out of range'):
        asyncio.run(graph.set_targets({'a': (0.3, 1), 'b': (1.5, 1)}))
    assert graph.targets == {}


class Client:
    """A service client stand-in: counts readiness checks; answers, or never does."""

    srv_name = '/mesh/a/set_target'

    def __init__(self) -> None:
        self.ready_checks = 0
        self.answer = True

    def service_is_ready(self) -> bool:
        self.ready_checks += 1
        return True

    def call_async(self, request):
        future = asyncio.get_running_loop().create_future()
        if self.answer:
            future.set_result('answer')
        return future

    def remove_pending_request(self, future) -> None:
        pass


class Calls:
    """What ``GraphClient._call`` uses: the time limit, ``until`` and the deadlines."""

    _call = GraphClient._call

    def __init__(self) -> None:
        self._seen_ready: set = set()
        self.logger = SimpleNamespace(warning=lambda text: None)
        self._deadlines = SimpleNamespace(future=self._future)

    def param(self, name: str) -> float:
        return 0.03

    async def until(self, predicate, timeout_s: float, what: str) -> None:
        assert predicate(), what

    @staticmethod
    async def _future(future, timeout_s: float, what: str):
        try:
            return await asyncio.wait_for(future, timeout_s)
        except asyncio.TimeoutError:
            raise TimeoutError(what) from None


def test_a_server_is_looked_for_once_until_a_call_to_it_times_out():
    calls, client = Calls(), Client()

    async def scenario():
        for _ in range(3):
            assert await calls._call(client, None, 'set_target of a') == 'answer'
        assert client.ready_checks == 1
        client.answer = False
        with pytest.raises(TimeoutError, match=r'no answer within 0.03 s \(3 tries\)'):
            await calls._call(client, None, 'set_target of a')
        client.answer = True
        await calls._call(client, None, 'set_target of a')
        assert client.ready_checks == 2      # looked for again after the timeout
    asyncio.run(scenario())
