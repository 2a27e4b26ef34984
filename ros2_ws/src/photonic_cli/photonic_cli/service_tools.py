"""
``photonic service|param|lifecycle``: the commands that call services.

``service list|call`` work on any service of the graph; ``param`` and
``lifecycle`` call a node's parameter and lifecycle services
(``<node>/get_parameters``, ``<node>/change_state``, ...), with the output of
``ros2 param`` and ``ros2 lifecycle``.
"""

from __future__ import annotations

import argparse
import time
from typing import Any, Callable

from .session import (cli_command, full_name, name_lines, node_name, print_lines, Session,
                      ToolError)

# Node services that only read, so a request may be sent again (Session.call).
_READ_ONLY_SERVICES = ('list_parameters', 'get_parameters', 'get_state',
                       'get_available_transitions')
# The labels of lifecycle_msgs' transitions a user requests (the node's own list).
TRANSITION_LABELS = ('configure', 'activate', 'deactivate', 'cleanup', 'shutdown')
# How long, at least, a node's list of services must stay the same, without
# the one wanted, before a call gives up on it.
NODE_SETTLED_S = 1.0
# The services rclpy and rclcpp create together for each kind (of a node).
SERVICE_FAMILIES = {
    'parameter': ('describe_parameters', 'get_parameter_types', 'get_parameters',
                  'list_parameters', 'set_parameters', 'set_parameters_atomically'),
    'lifecycle': ('change_state', 'get_available_states', 'get_available_transitions',
                  'get_state', 'get_transition_graph'),
}


@cli_command
def service_list(args: argparse.Namespace) -> int:
    """``photonic service list [-t]``."""
    with Session() as session:
        found = session.settle(lambda: sorted(session.node.get_service_names_and_types()),
                               args.spin_time)
    print_lines(name_lines(found, args.show_types, args.include_hidden_services))
    return 0


@cli_command
def service_call(args: argparse.Namespace) -> int:
    """``photonic service call SERVICE TYPE [VALUES]``: print the response as YAML."""
    from .messages import get_interface, parse_yaml, set_message_fields, to_yaml
    service_type = get_interface(args.service_type, 'srv')
    request = service_type.Request()
    set_message_fields(request, parse_yaml(args.values, 'the request'))
    name = full_name(args.service, service=True)
    with Session() as session:

        def other_type() -> str | None:
            found = dict(session.node.get_service_names_and_types()).get(name, [])
            others = [t for t in found if t != args.service_type]  # ours is in the graph too
            if others:  # a client of another type never sees the server
                return f'service {name} has type {", ".join(others)}, not {args.service_type}'
            return None

        def missing() -> str:
            return other_type() or (f'service {name} is not available (waited '
                                    f'{args.timeout:g} s; photonic service list shows the '
                                    'services)')
        response = session.call(service_type, name, request, args.timeout, missing,
                                refused=other_type)
    print_lines([to_yaml(response).rstrip('\n')])
    return 0


def _node_services(session: Session, node: str) -> set[str]:
    """Return the full names of the services the graph knows of ``node`` (none if unknown)."""
    from rclpy.node import NodeNameNonExistentError
    namespace, _, base = node.rpartition('/')
    try:
        return {name for name, _ in session.node.get_service_names_and_types_by_node(
            base, namespace or '/')}
    except NodeNameNonExistentError:
        return set()


def _node_missing(session: Session, node: str, services: str, timeout_s: float) -> \
        Callable[[], str]:
    def message() -> str:
        known = {f'{namespace.rstrip("/")}/{base}'
                 for base, namespace in session.node.get_node_names_and_namespaces()}
        if node not in known:
            return f'node {node} not found (waited {timeout_s:g} s)'
        family = {f'{node}/{name}' for name in SERVICE_FAMILIES[services]}
        if not _node_services(session, node) & family:
            return f'node {node} has no {services} services (waited {timeout_s:g} s)'
        return f'node {node} did not answer on its {services} services (waited {timeout_s:g} s)'
    return message


def _node_lacks_lifecycle(session: Session, node: str) -> Callable[[], str | None]:
    """Poll for proof that ``node`` is a plain node, with no lifecycle services.

    Endpoints reach the graph one by one, and on a busy machine with pauses
    of seconds, so one list without the service proves nothing. Proof is a
    list with all of a node's parameter services (rclpy and rclcpp make them
    first, in the node's constructor) and none of the lifecycle ones,
    unchanged for ``NODE_SETTLED_S`` or for as long as the node took to
    appear, whichever is longer. ``ros2 lifecycle get`` on a plain node
    answers at once too. A node without parameter services gets no such
    proof, nor does a call for parameter services: nearly every node has
    them, so a list without them is one still arriving, and the call waits
    out its timeout (``_node_missing`` then says what was seen).
    """
    kinds = {kind: {f'{node}/{name}' for name in names}
             for kind, names in SERVICE_FAMILIES.items()}
    seen: list[Any] = [None, 0.0, None]  # the list, since when, when the node appeared

    def lacks() -> str | None:
        names = _node_services(session, node)
        now = time.monotonic()
        if names != seen[0]:
            seen[:2] = [names, now]
        if names and seen[2] is None:
            seen[2] = now
        settled_s = max(NODE_SETTLED_S, (seen[2] or now) - session.start)
        if (kinds['parameter'] <= names and not names & kinds['lifecycle']
                and now - seen[1] >= settled_s):
            return f'node {node} has no lifecycle services'
        return None
    return lacks


def _node_call(session: Session, args: argparse.Namespace, kind: str, service: str,
               service_type: Any, **fields: Any) -> Any:
    """Call the node's ``<node>/<service>`` (one of its parameter or lifecycle services)."""
    node = node_name(args.node)
    request = service_type.Request(**fields)
    name = f'{node}/{service}'
    return session.call(service_type, name, request, args.timeout,
                        _node_missing(session, node, kind, args.timeout),
                        read_only=service in _READ_ONLY_SERVICES,
                        refused=_node_lacks_lifecycle(session, node)
                        if kind == 'lifecycle' else None)


@cli_command
def param_list(args: argparse.Namespace) -> int:
    """``photonic param list NODE``: the names, indented as ``ros2 param list NODE``."""
    from rcl_interfaces.srv import ListParameters
    node_name(args.node)
    with Session() as session:
        response = _node_call(session, args, 'parameter', 'list_parameters', ListParameters)
    print_lines([f'  {name}' for name in sorted(response.result.names)])
    return 0


def _value_labels() -> dict[int, str]:
    """``ros2 param get``'s words for each parameter type."""
    from rcl_interfaces.msg import ParameterType as Type
    return {Type.PARAMETER_BOOL: 'Boolean value is:', Type.PARAMETER_INTEGER: 'Integer value is:',
            Type.PARAMETER_DOUBLE: 'Double value is:', Type.PARAMETER_STRING: 'String value is:',
            Type.PARAMETER_BYTE_ARRAY: 'Byte values are:',
            Type.PARAMETER_BOOL_ARRAY: 'Boolean values are:',
            Type.PARAMETER_INTEGER_ARRAY: 'Integer values are:',
            Type.PARAMETER_DOUBLE_ARRAY: 'Double values are:',
            Type.PARAMETER_STRING_ARRAY: 'String values are:'}


@cli_command
def param_get(args: argparse.Namespace) -> int:
    """``photonic param get NODE NAME``: ``Double value is: 0.5`` (``--hide-type``: 0.5)."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    node = node_name(args.node)
    with Session() as session:
        response = _node_call(session, args, 'parameter', 'get_parameters', GetParameters,
                              names=[args.name])
    values, labels = list(response.values), _value_labels()
    if not values or values[0].type not in labels:
        raise ToolError(f'parameter {args.name!r} is not set on {node}')
    value = parameter_value_to_python(values[0])
    print_lines([str(value) if args.hide_type else f'{labels[values[0].type]} {value}'])
    return 0


@cli_command
def param_set(args: argparse.Namespace) -> int:
    """``photonic param set NODE NAME VALUE`` (YAML); exit 1 with the reason if refused."""
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import ListParameters, SetParameters
    from rclpy.parameter import Parameter as Value
    from .messages import parse_yaml
    node = node_name(args.node)
    # Our YAML (1e9 is a number), not rclpy's get_parameter_value (YAML 1.1: a string).
    try:
        value = Value(args.name, value=parse_yaml(args.value, 'the value')
                      ).get_parameter_value()
    except (TypeError, ValueError) as error:
        raise ToolError(f'{args.value!r} is not a parameter value ({error}): give a bool, '
                        'an integer, a float, a string or a list of one of those',
                        code=2) from None
    with Session() as session:
        response = _node_call(session, args, 'parameter', 'set_parameters', SetParameters,
                              parameters=[Parameter(name=args.name, value=value)])
        result = response.results[0]
        if not result.successful and 'undeclared' in result.reason:
            # rclpy's reason names no parameter ("undeclared parameter(s): []").
            declared = _node_call(session, args, 'parameter', 'list_parameters',
                                  ListParameters).result.names
            raise ToolError(f'{node} has no parameter {args.name!r}; it declares: '
                            f'{", ".join(sorted(declared)) or "none"}')
    if not result.successful:
        raise ToolError(f'setting {args.name} on {node} failed: {result.reason or "refused"}')
    print_lines(['Set parameter successful' + (f': {result.reason}' if result.reason else '')])
    return 0


@cli_command
def lifecycle_get(args: argparse.Namespace) -> int:
    """``photonic lifecycle get NODE``: ``active [3]``."""
    from lifecycle_msgs.srv import GetState
    node_name(args.node)
    with Session() as session:
        state = _node_call(session, args, 'lifecycle', 'get_state', GetState).current_state
    print_lines([f'{state.label} [{state.id}]'])
    return 0


@cli_command
def lifecycle_set(args: argparse.Namespace) -> int:
    """``photonic lifecycle set NODE TRANSITION`` (label or id), allowed from the current state."""
    from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
    node = node_name(args.node)
    if args.transition not in TRANSITION_LABELS and not args.transition.isdigit():
        raise ToolError(f'unknown transition {args.transition!r}: give a label '
                        f'({", ".join(TRANSITION_LABELS)}) or a transition id', code=2)
    with Session() as session:
        available = _node_call(session, args, 'lifecycle', 'get_available_transitions',
                               GetAvailableTransitions).available_transitions
        chosen = [t.transition for t in available
                  if args.transition in (t.transition.label, str(t.transition.id))]
        if not chosen:
            state = _node_call(session, args, 'lifecycle', 'get_state', GetState)
            allowed = ', '.join(f'{t.transition.label} [{t.transition.id}]' for t in available)
            raise ToolError(f'{node} cannot {args.transition!r} from state '
                            f'{state.current_state.label!r}; allowed: {allowed or "none"}')
        response = _node_call(session, args, 'lifecycle', 'change_state', ChangeState,
                              transition=chosen[0])
    if not response.success:
        raise ToolError(f'transition {chosen[0].label!r} of {node} failed')
    print_lines(['Transitioning successful'])
    return 0
