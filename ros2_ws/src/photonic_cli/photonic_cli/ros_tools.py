"""Thin wheel-route equivalents of ros2cli: ``photonic run|topic|service|param|lifecycle``.

The wheels have no ``ros2`` command, so these do what the project's users need
of ``ros2 run``, ``ros2 topic list|echo|hz``, ``ros2 service list|call``,
``ros2 param list|get|set`` and ``ros2 lifecycle get|set`` with the same
arguments and output, on rclpy and the ament index. There is no daemon: each
command is a short-lived hidden node (``_photonic_cli_<pid>``) on a private
context that waits for discovery itself, and every wait has a deadline
(``--timeout``; ``--spin-time`` for the lists). Bad input (names, types, YAML,
fields) exits 2 with a one-line error, a missing or refusing graph exits 1;
Ctrl-C and SIGTERM stop cleanly (exit 130 when they cut a wait short). rclpy
is imported inside the commands only, so ``photonic`` itself starts fast.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time
from typing import Any, Callable

from .messages import MessageError

_NODE_NAME = '_photonic_cli'  # hidden (leading _), with the pid appended
_TIMEOUT_HELP = 'seconds to wait for the graph (default: %(default)s)'


# Node services that only read, so a request may be sent again (Session.call).
_READ_ONLY_SERVICES = ('list_parameters', 'get_parameters', 'get_state',
                       'get_available_transitions')
RESEND_S = 5.0


class ToolError(Exception):
    """A one-line error for the user, with the exit code to leave with."""

    def __init__(self, message: str, code: int = 1) -> None:
        super().__init__(message)
        self.code = code


class _Interrupted(Exception):
    """SIGINT or SIGTERM arrived during a wait."""


def _command(function: Callable[[argparse.Namespace], int]) -> Callable[..., int]:
    """Wrap a command: one-line errors on stderr and exit codes instead of tracebacks."""
    def run(args: argparse.Namespace) -> int:
        try:
            return function(args)
        except ToolError as error:
            code = error.code
            text = str(error)
        except MessageError as error:
            code, text = 2, str(error)
        except (_Interrupted, KeyboardInterrupt):
            return 130
        print(f'photonic {args.command} {args.verb}: error: {text}', file=sys.stderr)
        return code
    return run


class _Session:
    """A hidden node on a private context, spun by waits that each have a deadline."""

    def __init__(self) -> None:
        from photonic_ros.runner import StopFlag
        self.stop = StopFlag()
        self.stop.install()  # before rclpy: no KeyboardInterrupt inside callbacks
        import rclpy
        from photonic_ros.runner import make_executor
        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context,
                   signal_handler_options=rclpy.SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f'{_NODE_NAME}_{os.getpid()}', context=self.context,
                                      start_parameter_services=False)
        # The project's executor, driven by spin_once (photonic_ros.runner).
        self.executor = make_executor('events', self.context)
        self.executor.add_node(self.node)
        self.start = time.monotonic()  # deadlines count from here: imports can be slow

    def __enter__(self) -> '_Session':
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)

    def wait(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        """Spin until ``condition()`` holds (True) or ``timeout_s`` passes (False)."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if self.stop.stop:
                raise _Interrupted()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            self.executor.spin_once(timeout_sec=min(0.05, remaining))
        return True

    def settle(self, snapshot: Callable[[], Any], spin_time: float) -> Any:
        """
        Wait for discovery and return the last ``snapshot()``.

        Returns once a node other than the hidden ones (this tool's and other
        tools') has been seen and neither the nodes nor the snapshot have
        changed for 0.5 s since, or after ``spin_time`` (``ros2 ... --no-daemon
        --spin-time`` spins for a fixed time instead).
        """
        def state() -> tuple[Any, list[tuple[str, str]]]:
            return snapshot(), sorted(self.node.get_node_names_and_namespaces())

        start = time.monotonic()
        last, changed = state(), start
        while not self.stop.stop:
            now = time.monotonic()
            if now - start >= spin_time or (_any_shown(last[1]) and now - changed >= 0.5):
                break
            self.executor.spin_once(timeout_sec=0.05)
            current = state()
            if current != last:
                last, changed = current, time.monotonic()
        if self.stop.stop:
            raise _Interrupted()
        return last[0]

    def call(self, service_type: Any, name: str, request: Any, timeout_s: float,
             missing: Callable[[], str] | None = None, read_only: bool = False,
             refused: Callable[[], str | None] | None = None) -> Any:
        """Call a service: wait for it and for the answer, each within ``timeout_s``.

        ``refused()``, polled while waiting for the service, names a reason to
        give up at once (a server of another type is never ready, so waiting
        out the timeout would only delay the answer). A ``read_only`` request is sent again every RESEND_S until an answer
        comes: right after a client appears, its request or the answer can be
        lost while the endpoints still match (a CI run lost a get_state so).
        """
        client = self.node.create_client(service_type, name)
        try:
            reason: list[str] = []

            def ready_or_refused() -> bool:
                if client.service_is_ready():
                    return True
                reason.extend(filter(None, [refused() if refused else None]))
                return bool(reason)
            if not self.wait(ready_or_refused, timeout_s):
                raise ToolError(missing() if missing else
                                f'service {name} is not available (waited {timeout_s:g} s)')
            if reason:
                raise ToolError(reason[0])
            deadline = time.monotonic() + timeout_s
            step = RESEND_S if read_only else timeout_s
            futures = []
            while True:
                futures.append(client.call_async(request))
                left = deadline - time.monotonic()
                if self.wait(lambda: any(f.done() for f in futures), max(0.0, min(step, left))):
                    return next(f for f in futures if f.done()).result()
                if time.monotonic() >= deadline:
                    tries = f' ({len(futures)} tries)' if len(futures) > 1 else ''
                    raise ToolError(f'service {name} did not answer within {timeout_s:g} s'
                                    + tries)
        finally:
            self.node.destroy_client(client)


def _any_shown(nodes: list[tuple[str, str]]) -> bool:
    """Tell whether a node is not hidden (a hidden name starts with ``_``)."""
    return any(not name.startswith('_') for name, _ in nodes)


def _full_name(name: str, service: bool = False) -> str:
    """Expand and validate a topic or service name as a node in ``/`` would (no ROS needed)."""
    from rclpy.exceptions import NameValidationException
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name
    try:
        full = expand_topic_name(name, _NODE_NAME, '/')
        validate_full_topic_name(full, is_service=service)
    except (NameValidationException, ValueError, RuntimeError) as error:
        what = 'service' if service else 'topic'
        raise ToolError(f'invalid {what} name {name!r}: {_reason(error)}', 2) from None
    return full


def _reason(error: Exception) -> str:
    """First line of an rcl error, without its 'topic name ... is invalid:' and C source."""
    text = str(error).splitlines()[0]
    text = re.sub(r', at /\S+:\d+$', '', text)
    text = re.sub(r'^(Invalid \w+ name: |\w+ name .* is invalid: )', '', text)
    return text.rstrip(':')


def _add_timeout(parser: argparse.ArgumentParser, default: float = 10.0) -> None:
    parser.add_argument('--timeout', type=float, default=default, metavar='S',
                        help=_TIMEOUT_HELP)


def _add_spin_time(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--spin-time', type=float, default=5.0, metavar='S',
                        help='longest wait for discovery; stops earlier once other nodes are '
                             'seen and nothing changed for 0.5 s (default: %(default)s)')


def _print_lines(lines: list[str]) -> None:
    try:
        for line in lines:
            print(line)
        sys.stdout.flush()
    except BrokenPipeError:  # photonic topic list | head
        _silence_stdout()


def _silence_stdout() -> None:
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


# --- photonic run ------------------------------------------------------------------

def run(args: argparse.Namespace) -> int:
    """``photonic run PACKAGE EXECUTABLE [ARGS...]``: exec it from the ament index."""
    from .processes import find_executable
    try:
        path = str(find_executable(args.package, args.executable))
    except FileNotFoundError as error:
        print(f'photonic run: error: {error}', file=sys.stderr)
        return 1
    argv = list(args.argv)
    if argv[:1] == ['--']:
        argv = argv[1:]
    try:
        os.execv(path, [path, *argv])
    except OSError as error:
        print(f'photonic run: error: cannot execute {path}: {error.strerror}', file=sys.stderr)
        return 1
    return 0  # not reached


# --- photonic topic ------------------------------------------------------------------

def _list(names_and_types: list[tuple[str, list[str]]], show_types: bool,
          include_hidden: bool) -> list[str]:
    from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
    lines = []
    for name, types in sorted(names_and_types):
        if include_hidden or not topic_or_service_is_hidden(name):
            lines.append(f'{name} [{", ".join(types)}]' if show_types else name)
    return lines


@_command
def topic_list(args: argparse.Namespace) -> int:
    """``photonic topic list [-t]``."""
    with _Session() as session:
        found = session.settle(lambda: sorted(session.node.get_topic_names_and_types()),
                               args.spin_time)
    _print_lines(_list(found, args.show_types, args.include_hidden_topics))
    return 0


def _topic_class(session: _Session, topic: str, type_name: str | None,
                 deadline: float) -> Any:
    """Message class of ``topic``: the named type, else the graph's; waits for a publisher."""
    from .messages import get_interface
    message_class = get_interface(type_name) if type_name else None
    session.wait(lambda: session.node.count_publishers(topic) > 0,
                 max(0.0, deadline - time.monotonic()))
    types = dict(session.node.get_topic_names_and_types()).get(topic, [])
    if message_class is not None:
        if types and type_name not in types and _canonical(type_name) not in types:
            raise ToolError(f'topic {topic} has type {", ".join(types)}, not {type_name}')
        return message_class
    if not types:
        raise ToolError(f'topic {topic} is not in the graph (waited '
                        f'{deadline - session.start:.3g} s; photonic topic list shows the '
                        'topics)')
    if len(types) > 1:
        raise ToolError(f'topic {topic} has several types ({", ".join(types)}): name one')
    return get_interface(types[0])


def _canonical(type_name: str) -> str:
    package, *rest = type_name.split('/')
    return '/'.join([package, 'msg', rest[-1]])


def _qos(session: _Session, topic: str, args: argparse.Namespace, depth: int,
         history: bool = True) -> Any:
    """Return a QoS matching the publishers (as ros2cli's choose_qos) unless --qos-* say.

    Without ``history``, volatile unless --qos-durability says: a rate counts new messages.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    publishers = session.node.get_publishers_info_by_topic(topic)
    reliable = bool(publishers) and all(
        p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    latched = bool(publishers) and all(
        p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
    reliability = args.qos_reliability or ('reliable' if reliable or not publishers
                                           else 'best_effort')
    durability = args.qos_durability or ('transient_local' if latched and history
                                         else 'volatile')
    return QoSProfile(depth=args.qos_depth or depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL
                      if durability == 'transient_local' else DurabilityPolicy.VOLATILE)


def _add_qos(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--qos-reliability', choices=('reliable', 'best_effort'),
                        help="default: the publishers' (reliable if all are)")
    parser.add_argument('--qos-durability', choices=('transient_local', 'volatile'),
                        help="default: the publishers' (transient_local if all are: latched "
                             'topics); volatile for hz')
    parser.add_argument('--qos-depth', type=int, help='queue depth')


@_command
def topic_echo(args: argparse.Namespace) -> int:
    """``photonic topic echo TOPIC [TYPE] [--once] [--field a.b]``: YAML, ``---`` between."""
    from .messages import field_path, get_field, get_interface, to_yaml
    topic = _full_name(args.topic)
    if args.message_type:  # bad input fails before any waiting
        named = get_interface(args.message_type)
        if args.field:
            field_path(named, args.field)
    with _Session() as session:
        deadline = session.start + args.timeout
        message_class = _topic_class(session, topic, args.message_type, deadline)
        fields = field_path(message_class, args.field) if args.field else []
        received = []

        def on_message(message: Any) -> None:
            if args.once and received:
                return
            received.append(True)
            try:
                sys.stdout.write(to_yaml(get_field(message, fields)) + '---\n')
                sys.stdout.flush()
            except BrokenPipeError:
                _silence_stdout()
                session.stop.stop = True
        session.node.create_subscription(message_class, topic, on_message,
                                         _qos(session, topic, args, 10))
        if args.once:
            if not session.wait(lambda: bool(received), max(0.0, deadline - time.monotonic())):
                raise ToolError(f'no message on {topic} within {args.timeout:g} s')
        else:
            while not session.stop.stop:
                session.executor.spin_once(timeout_sec=0.1)
    return 0


class _Rate:
    """Receive times of a topic and the statistics ``ros2 topic hz`` prints."""

    def __init__(self, window: int) -> None:
        from collections import deque
        self.times: Any = deque(maxlen=window + 1)
        self.count = 0
        self.reported = 0

    def tick(self, message: Any) -> None:
        self.times.append(time.monotonic())
        self.count += 1

    def report(self) -> str | None:
        """Average rate, min/max/std dev of the periods in the window (None: too few)."""
        stamps = list(self.times)
        periods = [b - a for a, b in zip(stamps, stamps[1:])]
        if not periods or sum(periods) <= 0:
            return None
        mean = sum(periods) / len(periods)
        std = math.sqrt(sum((p - mean) ** 2 for p in periods) / len(periods))
        self.reported = self.count
        return (f'average rate: {1.0 / mean:.3f}\n\tmin: {min(periods):.3f}s '
                f'max: {max(periods):.3f}s std dev: {std:.5f}s window: {len(stamps)}')


@_command
def topic_hz(args: argparse.Namespace) -> int:
    """``photonic topic hz TOPIC [--window N] [--count N | --duration S]``."""
    from .messages import get_interface
    topic = _full_name(args.topic)
    if args.message_type:
        get_interface(args.message_type)
    with _Session() as session:
        deadline = session.start + args.timeout
        message_class = _topic_class(session, topic, args.message_type, deadline)
        rate = _Rate(max(1, args.window))
        session.node.create_subscription(message_class, topic, rate.tick,
                                         _qos(session, topic, args, 100, history=False),
                                         raw=True)
        if not session.wait(lambda: rate.count > 0, max(0.0, deadline - time.monotonic())):
            raise ToolError(f'no message on {topic} within {args.timeout:g} s')
        start = time.monotonic()
        next_report = start + 1.0
        while not session.stop.stop:
            now = time.monotonic()
            if args.duration is not None and now - start >= args.duration:
                break
            if args.count is not None and rate.count >= args.count:
                break
            if now >= next_report:
                next_report += 1.0
                if rate.count > rate.reported:
                    _print_lines([rate.report() or 'not enough messages yet'])
            session.executor.spin_once(timeout_sec=min(0.05, max(0.0, next_report - now)))
        text = rate.report()
    if text is None:
        raise ToolError(f'only {rate.count} message on {topic}: no rate')
    _print_lines([text])
    return 0


# --- photonic service ----------------------------------------------------------------

@_command
def service_list(args: argparse.Namespace) -> int:
    """``photonic service list [-t]``."""
    with _Session() as session:
        found = session.settle(lambda: sorted(session.node.get_service_names_and_types()),
                               args.spin_time)
    _print_lines(_list(found, args.show_types, args.include_hidden_services))
    return 0


@_command
def service_call(args: argparse.Namespace) -> int:
    """``photonic service call SERVICE TYPE [VALUES]``: print the response as YAML."""
    from .messages import get_interface, parse_yaml, set_message_fields, to_yaml
    service_type = get_interface(args.service_type, 'srv')
    request = service_type.Request()
    set_message_fields(request, parse_yaml(args.values, 'the request'))
    name = _full_name(args.service, service=True)
    with _Session() as session:

        def other_type() -> str | None:
            found = dict(session.node.get_service_names_and_types()).get(name, [])
            others = [t for t in found if t != args.service_type]  # ours is in the graph too
            if others:  # a client of another type never sees the server
                return f'service {name} has type {", ".join(others)}, not {args.service_type}'
            return None

        def missing() -> str:
            return other_type() or (f'service {name} is not available (waited '
                                    f'{args.timeout:g} s; photonic service list shows the services)')
        response = session.call(service_type, name, request, args.timeout, missing,
                                refused=other_type)
    _print_lines([to_yaml(response).rstrip('\n')])
    return 0


# --- photonic param and lifecycle ------------------------------------------------------

def _node_name(name: str) -> str:
    """Fully qualified node name (a leading ``/`` added), checked like rcl checks it."""
    from rclpy.exceptions import NameValidationException
    from rclpy.validate_namespace import validate_namespace
    from rclpy.validate_node_name import validate_node_name
    full = name if name.startswith('/') else f'/{name}'
    namespace, _, base = full.rpartition('/')
    try:
        validate_namespace(namespace or '/')
        validate_node_name(base)
    except NameValidationException as error:
        raise ToolError(f'invalid node name {name!r}: {_reason(error)}', 2) from None
    return full


def _node_missing(session: _Session, node: str, services: str, timeout_s: float) -> \
        Callable[[], str]:
    def message() -> str:
        known = {f'{namespace.rstrip("/")}/{base}'
                 for base, namespace in session.node.get_node_names_and_namespaces()}
        if node not in known:
            return f'node {node} not found (waited {timeout_s:g} s)'
        return f'node {node} has no {services} services'
    return message


def _node_call(session: _Session, args: argparse.Namespace, kind: str, service: str,
               service_type: Any, **fields: Any) -> Any:
    """Call the node's ``<node>/<service>`` (one of its parameter or lifecycle services)."""
    node = _node_name(args.node)
    request = service_type.Request(**fields)
    return session.call(service_type, f'{node}/{service}', request, args.timeout,
                        _node_missing(session, node, kind, args.timeout),
                        read_only=service in _READ_ONLY_SERVICES)


@_command
def param_list(args: argparse.Namespace) -> int:
    """``photonic param list NODE``: the names, indented as ``ros2 param list NODE``."""
    from rcl_interfaces.srv import ListParameters
    _node_name(args.node)
    with _Session() as session:
        response = _node_call(session, args, 'parameter', 'list_parameters', ListParameters)
    _print_lines([f'  {name}' for name in sorted(response.result.names)])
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


@_command
def param_get(args: argparse.Namespace) -> int:
    """``photonic param get NODE NAME``: ``Double value is: 0.5`` (``--hide-type``: 0.5)."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    node = _node_name(args.node)
    with _Session() as session:
        response = _node_call(session, args, 'parameter', 'get_parameters', GetParameters,
                              names=[args.name])
    values, labels = list(response.values), _value_labels()
    if not values or values[0].type not in labels:
        raise ToolError(f'parameter {args.name!r} is not set on {node}')
    value = parameter_value_to_python(values[0])
    _print_lines([str(value) if args.hide_type else f'{labels[values[0].type]} {value}'])
    return 0


@_command
def param_set(args: argparse.Namespace) -> int:
    """``photonic param set NODE NAME VALUE`` (YAML); exit 1 with the reason if refused."""
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import get_parameter_value
    from .messages import parse_yaml
    node = _node_name(args.node)
    parse_yaml(args.value, 'the value')  # get_parameter_value lets some YAML errors through
    value = get_parameter_value(args.value)
    with _Session() as session:
        response = _node_call(session, args, 'parameter', 'set_parameters', SetParameters,
                              parameters=[Parameter(name=args.name, value=value)])
    result = response.results[0]
    if not result.successful:
        raise ToolError(f'setting {args.name} on {node} failed: {result.reason or "refused"}')
    _print_lines(['Set parameter successful' + (f': {result.reason}' if result.reason else '')])
    return 0


@_command
def lifecycle_get(args: argparse.Namespace) -> int:
    """``photonic lifecycle get NODE``: ``active [3]``."""
    from lifecycle_msgs.srv import GetState
    _node_name(args.node)
    with _Session() as session:
        state = _node_call(session, args, 'lifecycle', 'get_state', GetState).current_state
    _print_lines([f'{state.label} [{state.id}]'])
    return 0


@_command
def lifecycle_set(args: argparse.Namespace) -> int:
    """``photonic lifecycle set NODE TRANSITION`` (label or id), allowed from the current state."""
    from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
    node = _node_name(args.node)
    with _Session() as session:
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
    _print_lines(['Transitioning successful'])
    return 0


# --- argument parsers ------------------------------------------------------------------

def add_commands(commands: Any) -> None:
    """Register ``run``, ``topic``, ``service``, ``param`` and ``lifecycle`` on the subparsers."""
    parser = commands.add_parser('run', help='run an executable of a package (ros2 run)')
    parser.add_argument('package', help='package name (ament index)')
    parser.add_argument('executable', help='executable in lib/<package>/')
    parser.add_argument('argv', nargs=argparse.REMAINDER,
                        help='arguments passed on untouched, --ros-args ... included')
    parser.set_defaults(run=run)

    verbs = _verbs(commands, 'topic', 'list, echo and measure topics (ros2 topic)')
    parser = verbs.add_parser('list', help='list the topics of the graph')
    parser.add_argument('-t', '--show-types', action='store_true', help='show their types')
    parser.add_argument('--include-hidden-topics', action='store_true')
    _add_spin_time(parser)
    parser.set_defaults(run=topic_list)
    for verb, function, helptext in (
            ('echo', topic_echo, 'print the messages of a topic as YAML'),
            ('hz', topic_hz, 'print the rate of a topic')):
        parser = verbs.add_parser(verb, help=helptext)
        parser.add_argument('topic', help='topic name, e.g. /mesh/gen_r0_psi/state')
        parser.add_argument('message_type', nargs='?',
                            help='e.g. photonic_interfaces/msg/SectionState (default: '
                                 "the graph's)")
        _add_qos(parser)
        _add_timeout(parser)
        parser.set_defaults(run=function)
        if verb == 'echo':
            parser.add_argument('--once', action='store_true',
                                help='print one message and exit (within --timeout)')
            parser.add_argument('--field', help='print only this field, e.g. header.stamp')
        else:
            parser.add_argument('--window', type=int, default=10000,
                                help='messages the statistics use (default: %(default)s)')
            parser.add_argument('--count', type=int, help='stop after this many messages')
            parser.add_argument('--duration', type=float, help='stop after this many seconds')

    verbs = _verbs(commands, 'service', 'list and call services (ros2 service)')
    parser = verbs.add_parser('list', help='list the services of the graph')
    parser.add_argument('-t', '--show-types', action='store_true', help='show their types')
    parser.add_argument('--include-hidden-services', action='store_true')
    _add_spin_time(parser)
    parser.set_defaults(run=service_list)
    parser = verbs.add_parser('call', help='call a service, print the response as YAML')
    parser.add_argument('service', help='service name, e.g. /mesh/gen_r0_psi/set_target')
    parser.add_argument('service_type', help='e.g. photonic_interfaces/srv/SetTarget')
    parser.add_argument('values', nargs='?', default='{}',
                        help="request fields as YAML, e.g. '{target_pr: 0.3, slope: 1}'")
    _add_timeout(parser)
    parser.set_defaults(run=service_call)

    verbs = _verbs(commands, 'param', "list, get and set a node's parameters (ros2 param)")
    for verb, function, extra in (('list', param_list, ()), ('get', param_get, ('name',)),
                                  ('set', param_set, ('name', 'value'))):
        parser = verbs.add_parser(verb, help=f'{verb} parameters')
        parser.add_argument('node', help='node name, e.g. /mesh/gen_r0_psi')
        for name in extra:
            parser.add_argument(name, help='parameter value as YAML' if name == 'value'
                                else 'parameter name')
        if verb == 'get':
            parser.add_argument('--hide-type', action='store_true', help='print the value only')
        _add_timeout(parser)
        parser.set_defaults(run=function)

    verbs = _verbs(commands, 'lifecycle', 'get and change the state of a lifecycle node '
                                          '(ros2 lifecycle)')
    parser = verbs.add_parser('get', help='print the current state')
    parser.add_argument('node', help='node name, e.g. /mesh/gen_r0_psi')
    _add_timeout(parser)
    parser.set_defaults(run=lifecycle_get)
    parser = verbs.add_parser('set', help='trigger a transition')
    parser.add_argument('node', help='node name, e.g. /mesh/gen_r0_psi')
    parser.add_argument('transition',
                        help='configure, activate, deactivate, cleanup or shutdown (or its id)')
    _add_timeout(parser)
    parser.set_defaults(run=lifecycle_set)


def _verbs(commands: Any, command: str, helptext: str) -> Any:
    parser = commands.add_parser(command, help=helptext, description=helptext)
    return parser.add_subparsers(dest='verb', required=True)
