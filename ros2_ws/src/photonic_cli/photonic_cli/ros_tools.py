"""Thin wheel-route equivalents of ros2cli: ``photonic run|topic|service|param|lifecycle``.

The wheels have no ``ros2`` command, so these do what the project's users need
of ``ros2 run``, ``ros2 topic list|info|echo|hz``, ``ros2 service list|call``,
``ros2 param list|get|set`` and ``ros2 lifecycle get|set`` with the same
arguments and output, on rclpy and the ament index. There is no daemon: each
command is a short-lived hidden node (``_photonic_cli_<pid>``) on a private
context that waits for discovery itself, and every wait has a deadline
(``--timeout``; ``--spin-time`` for the lists). Bad input (names, types, YAML,
fields) exits 2 with a one-line error, a missing or refusing graph exits 1;
Ctrl-C and SIGTERM stop cleanly (exit 130 when they cut a wait short). rclpy
is imported inside the commands only, so ``photonic`` itself starts fast.

This module builds their command line and runs ``photonic run``; the
commands live beside it: ``topic_tools`` (``topic``), ``service_tools``
(``service``, ``param``, ``lifecycle``: all service calls) and ``session``
(the hidden node, its deadline-bound waits and the shared name and output
helpers).
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from .service_tools import (lifecycle_get, lifecycle_set, param_get, param_list, param_set,
                            service_call, service_list)
from .topic_tools import topic_echo, topic_hz, topic_info, topic_list

_TIMEOUT_HELP = 'seconds to wait for the graph (default: %(default)s)'


def _add_timeout(parser: argparse.ArgumentParser, default: float = 10.0) -> None:
    parser.add_argument('--timeout', type=float, default=default, metavar='S',
                        help=_TIMEOUT_HELP)


def _add_spin_time(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--spin-time', type=float, default=5.0, metavar='S',
                        help='longest wait for discovery; stops earlier once other nodes are '
                             'seen and nothing changed for 0.5 s (default: %(default)s)')


def _add_qos(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--qos-reliability', choices=('reliable', 'best_effort'),
                        help="default: the publishers' (reliable if all are)")
    parser.add_argument('--qos-durability', choices=('transient_local', 'volatile'),
                        help="default: the publishers' (transient_local if all are: latched "
                             'topics); volatile for hz')
    parser.add_argument('--qos-depth', type=int, help='queue depth')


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
    parser = verbs.add_parser('info', help='print the type, publisher and subscription count')
    parser.add_argument('topic', help='topic name, e.g. /mesh/gen_r0_psi/state')
    parser.add_argument('-v', '--verbose', action='store_true',
                        help='list each publisher and subscription with its node and QoS')
    _add_spin_time(parser)
    parser.set_defaults(run=topic_info)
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
            parser.add_argument('--detectors', help='/chip/photocurrents: print only the '
                                'currents of these detectors, by id (comma-separated, e.g. '
                                'mzi_c0_r0_b2,mzi_c0_r0_c1; /chip/detectors lists them)')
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
