"""``photonic``: the project's command-line tool.

``photonic up CONFIG`` starts the whole graph from one YAML config (the chip
node and every section controller, hosted in one process or one process per
section, with the Fast DDS discovery server past 30 processes) and stops it
cleanly on Ctrl-C or SIGTERM. ``photonic mvm CONFIG`` does the same with the
orchestrator, programs the config's target, runs its matrix-vector products
and prints the table (``make demo``). ``ros2 launch`` is not on the wheel route; on a
full install the same config can be started with the launch file.

The thin wheel-route equivalents of ros2cli live beside it: ``run``, ``topic``,
``service``, ``param``, ``lifecycle`` (parsers in ros_tools.py) and ``bag``
(parsers in bag_tools.py); ``status`` shows every section of a running graph
(status.py) and ``plot`` draws the paper's figures from a bag or a report
(plots.py).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

from photonic_ros.middleware import configure_process, ENV as GRAPH_ID_ENV, \
    SHARED_MEMORY_ENV
import yaml

from .bag_tools import add_parser as add_bag_commands
from .foxglove_bridge import add_foxglove_command
from .foxglove_layout import add_foxglove_layout_command
from .plots import add_plot_command
from .ros_tools import add_commands
from .status import add_status_command

if TYPE_CHECKING:
    from .graph_config import GraphConfig
    from .processes import Child, Restarts, Supervisor

# The processes that are not controllers: their death stops the graph.
_NOT_CONTROLLERS = ('chip', 'orchestrator', 'discovery_server')


def graph_commands(config: GraphConfig, params_file: Path) -> list[tuple[str, list[str]]]:
    """List the processes of the graph as (name, argv), all reading ``params_file``."""
    from .processes import find_executable
    commands = []
    for process in config.processes():
        argv = [str(find_executable(process.package, process.executable)), *process.arguments,
                '--ros-args', '--params-file', str(params_file)]
        if process.node_name:
            argv += ['-r', f'__node:={process.node_name}']
        if process.namespace:
            argv += ['-r', f'__ns:={process.namespace}']
        commands.append((process.name, argv))
    return commands


def stop_stages(names: list[str]) -> list[list[str]]:
    """Order the graph's stop so that nothing in flight to the recorder is lost.

    The chip first: it stops stepping and stays until the recorder holds its
    last sample. Then the controllers, now idle; then the orchestrator and its
    recorder; the discovery server (not named here) last.
    """
    controllers = [n for n in names if n not in _NOT_CONTROLLERS]
    return [stage for stage in (['chip'], controllers, ['orchestrator'])
            if set(stage) & set(names)]


def _stop_on_signals() -> dict[str, bool]:
    flag = {'stop': False}

    def handler(signum: int, frame: object) -> None:
        flag['stop'] = True
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return flag


def up(args: argparse.Namespace) -> int:
    """Run ``photonic up`` (or ``photonic mvm``); returns the exit code."""
    # The graph's modules (numpy, scipy through the core) load only for up and mvm,
    # so the thin tools start fast.
    from .graph_config import ConfigError, load_config
    from .processes import default_log_dir, discovery_server_argv, free_port, Restarts, \
        Supervisor
    mvm = args.command == 'mvm'
    try:
        config = load_config(args.config)
        names = [p.name for p in config.processes()] + (
            ['discovery_server'] if config.use_discovery_server() else [])
        chosen = only_processes(names, args.only) if args.only else names
        if mvm and config.orchestrator is None:
            raise ConfigError(f'{args.config}: photonic mvm needs an orchestrator: section')
        if mvm and args.timeout is not None and not 0 < args.timeout < float('inf'):
            raise ConfigError(f'--timeout {args.timeout:g}: give a positive number of seconds')
        graph_id = config.run_graph_id(args.graph_id)
    except ValueError as error:   # a ConfigError, a bad --only or graph id
        print(f'photonic {args.command}: error: {error}', file=sys.stderr)
        return 2
    if graph_id:
        os.environ[GRAPH_ID_ENV] = graph_id
    # Every process of the graph, and the monitor here, in the graph's partition.
    configure_process()
    if graph_id:
        print(f'photonic {args.command}: graph id {graph_id} (other tools reach it with '
              f'{GRAPH_ID_ENV}={graph_id})', flush=True)
    flag = _stop_on_signals()
    workdir = Path(tempfile.mkdtemp(prefix='photonic_up_'))
    params_file = workdir / 'params.yaml'
    # photonic mvm's ground-truth reader is there from the chip's sample 0, as the
    # recorder is: one that matched late could find the output screen already on.
    truth_at_start = mvm and 'chip' in chosen
    params_file.write_text(yaml.safe_dump(config.params_file(truth_observers=int(truth_at_start)),
                                          sort_keys=False))
    log_dir = Path(args.log_dir) if args.log_dir else default_log_dir(Path(args.config))
    supervisor = Supervisor(dict(os.environ), log_dir, args.verbose)
    print(f'photonic {args.command}: node logs in {log_dir}'
          + ('' if args.verbose else ' (warnings and errors shown here; --verbose: all)'),
          flush=True)
    monitor = None
    experiment = None
    code = 0
    try:
        if 'discovery_server' in chosen:
            port = config.discovery_port or free_port()
            server = supervisor.start('discovery_server', discovery_server_argv(port))
            print(f'photonic up: started discovery_server (pid {server.process.pid}) on '
                  f'127.0.0.1:{port}', flush=True)
            # Every process of the graph, and the monitor here, use the server.
            os.environ['ROS_DISCOVERY_SERVER'] = f'127.0.0.1:{port}'
            supervisor.env['ROS_DISCOVERY_SERVER'] = os.environ['ROS_DISCOVERY_SERVER']
        commands = [(name, argv) for name, argv in graph_commands(config, params_file)
                    if name in chosen]
        for name, argv in commands:
            child = supervisor.start(name, argv)
            print(f'photonic up: started {name} (pid {child.process.pid})', flush=True)
        print(f'photonic up: {len(commands)} processes from {config.source} '
              f'({len(config.sections)} sections, controllers {config.controller_mode})',
              flush=True)
        if mvm:
            from .experiment import Experiment
            report = Path(args.report) if args.report else None
            timeout = args.timeout if args.timeout is not None else config.orchestrator.timeout_s
            experiment = Experiment(config, report, timeout, truth_at_start)
            experiment.start()
        elif args.until_locked is not None:
            monitor = _Monitor(config)
        start = time.monotonic()
        controllers = {name for name, _ in commands if name not in _NOT_CONTROLLERS}
        restarts, due = Restarts(config.restarts), {}
        while not flag['stop']:
            fatal = _supervise(supervisor, controllers, restarts, due)
            if fatal:
                names = ', '.join(f'{c.name} (exit {c.process.returncode})' for c in fatal)
                print(f'photonic up: error: {names} stopped; stopping the graph',
                      file=sys.stderr)
                code = 1
                break
            elapsed = time.monotonic() - start
            if args.duration is not None and elapsed >= args.duration:
                break
            if experiment is not None:
                experiment.thread.join(timeout=0.1)
                if experiment.code is not None:
                    if experiment.code:
                        print(f'photonic mvm: error: {experiment.error}', file=sys.stderr)
                    code = experiment.code
                    break
            elif monitor is not None:
                monitor.spin(0.1)
                if monitor.node.all_locked():
                    monitor.print(f'locked after {elapsed:.1f} s')
                    break
                if elapsed >= args.until_locked:
                    monitor.print(f'NOT locked after {args.until_locked:.0f} s')
                    code = 1
                    break
            else:
                time.sleep(0.1)
        if flag['stop'] and experiment is not None and experiment.code is None:
            print('photonic mvm: interrupted before the experiment finished', file=sys.stderr)
            code = 130
    finally:
        if experiment is not None:
            experiment.stop.set()
            experiment.thread.join(timeout=10.0)
        if monitor is not None:
            monitor.close()
        results = supervisor.stop(stop_stages([c.name for c in supervisor.children]))
        supervisor.flush_logs()
        for path in workdir.iterdir():
            path.unlink()
        workdir.rmdir()
    unclean = {n: c for n, c in results.items() if c not in (0, -signal.SIGINT)}
    print(f'photonic up: stopped {len(results)} processes'
          + (f'; not clean: {unclean}' if unclean else ''), flush=True)
    return code


def _supervise(supervisor: Supervisor, restartable: set[str], restarts: Restarts,
               due: dict[str, float]) -> list[Child]:
    """Restart dead controller processes when due; return the deaths that stop the graph.

    A restarted controller resumes from the voltage the chip holds on each of
    its heaters (``resume_from_chip``), and the lockstep chip steps on without
    it meanwhile (it holds a gone section), so the rest of the mesh stays locked.
    """
    now, fatal = time.monotonic(), []
    for child in supervisor.failed():
        if child.name in due:
            continue
        when = restarts.schedule(child.name, now) if child.name in restartable else None
        if when is None:
            fatal.append(child)
            continue
        due[child.name] = when
        print(f'photonic up: error: {child.name} (exit {child.process.returncode}) died; '
              f'restarting it in {when - now:.0f} s (restart {restarts.counts[child.name]} of '
              f'{restarts.limit})', file=sys.stderr, flush=True)
    for name, when in list(due.items()):
        if not fatal and now >= when:
            del due[name]
            # UDP only: the others may write into its predecessor's shared-memory port
            # for a while (it takes the dead process's participant id, and the port).
            child = supervisor.restart(name, ['-p', 'resume_from_chip:=true'],
                                       {SHARED_MEMORY_ENV: '0'})
            print(f'photonic up: restarted {name} (pid {child.process.pid})', flush=True)
    return fatal


class _Monitor:
    """The lock monitor node on its own context (imported lazily: rclpy is heavy).

    While it waits it says how far the lock is (a spinner, or a line per stage).
    """

    def __init__(self, config: GraphConfig) -> None:
        import rclpy
        from rich.console import Console
        from .progress import Progress
        self.progress = Progress(Console())
        from photonic_ros.runner import make_executor
        from .monitor import LockMonitor
        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=rclpy.SignalHandlerOptions.NO)
        self.node = LockMonitor(config.sections, context=self.context)
        # The EventsExecutor serves messages in arrival order; the single-threaded
        # one takes the first ready subscription and starves the last of many.
        self.executor = make_executor('events', self.context)
        self.executor.add_node(self.node)

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=max(0.0, deadline - time.monotonic()))
        self.progress.update(self.node.progress())

    def print(self, title: str) -> None:
        from rich.console import Console
        self.progress.stop()
        console = Console()
        if not console.is_terminal:
            console = Console(width=110)  # logs and pipes: room for every column
        console.print(self.node.table(title))

    def close(self) -> None:
        self.progress.stop()
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def only_processes(names: list[str], only: str) -> list[str]:
    """Return the processes ``--only`` names (``controllers``: every controller process).

    ValueError names a word that is no process of the graph, and the processes.
    """
    wanted = {word.strip() for word in only.split(',') if word.strip()}
    chosen = [n for n in names if n in wanted
              or ('controllers' in wanted and n not in _NOT_CONTROLLERS)]
    unknown = sorted(w for w in wanted if w != 'controllers' and w not in names)
    if unknown or not chosen:
        raise ValueError(f'--only {only}: {", ".join(unknown) or "nothing"} is no process of '
                         f'this graph; its processes are {", ".join(names)} (controllers: '
                         'every controller process)')
    return chosen


def _add_process_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--only', metavar='NAMES',
                        help='start only these processes of the config, comma-separated: '
                        'chip, controllers (all of them), orchestrator, discovery_server or '
                        'a process name (a graph split over machines: README)')
    parser.add_argument('--log-dir', help='write the output of each process to DIR/<name>.log '
                        '(default: a new folder under $ROS_LOG_DIR or ~/.ros/log)')
    parser.add_argument('--verbose', action='store_true',
                        help="stream every process's output here too, not only warnings and "
                        'errors')
    parser.add_argument('--graph-id', metavar='ID',
                        help='keep this graph apart from every other on the domain (a DDS '
                        "partition; auto: a new id). Default: the config's graph_id, else "
                        f"${GRAPH_ID_ENV}, else the domain's default partition")


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of ``photonic``."""
    parser = argparse.ArgumentParser(prog='photonic', description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest='command', required=True)
    up_parser = commands.add_parser('up', help='start the graph from a YAML config')
    up_parser.add_argument('config', help='graph config (see photonic_cli/graph_config.py)')
    up_parser.add_argument('--duration', type=float, help='stop after this many seconds')
    up_parser.add_argument('--until-locked', type=float, metavar='TIMEOUT_S',
                           help='print the sections and stop once all are locked '
                                '(exit 1 if not within TIMEOUT_S)')
    _add_process_options(up_parser)
    up_parser.set_defaults(run=up)
    mvm_parser = commands.add_parser(
        'mvm', help="start the graph with the orchestrator, program the config's target, "
        'run its matrix-vector products, print the table, stop')
    mvm_parser.add_argument('config', help='graph config with an orchestrator: section')
    mvm_parser.add_argument('--report', help='write the results as JSON to this file')
    mvm_parser.add_argument('--timeout', type=float,
                            help='limit for each stage: start, bring-up, programming, each '
                            "product (s; default: the config's orchestrator.timeout_s, or 300)")
    _add_process_options(mvm_parser)
    mvm_parser.set_defaults(run=up, duration=None, until_locked=None)
    add_commands(commands)  # run, topic, service, param, lifecycle (ros_tools.py)
    add_bag_commands(commands)  # bag info, record, play, reindex (bag_tools.py)
    add_status_command(commands)  # status (status.py)
    add_plot_command(commands)  # plot (plots.py)
    add_foxglove_command(commands)  # foxglove (foxglove_bridge.py)
    add_foxglove_layout_command(commands)  # foxglove-layout (foxglove_layout.py)
    return parser


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``photonic`` console script."""
    args = build_parser().parse_args(argv)
    try:
        if args.command not in ('up', 'mvm', 'run'):   # up joins its own graph, run a node's
            configure_process()
    except ValueError as error:
        print(f'photonic: error: {GRAPH_ID_ENV}: {error}', file=sys.stderr)
        sys.exit(2)
    sys.exit(args.run(args))
