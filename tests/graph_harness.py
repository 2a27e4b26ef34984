"""The real chip node and real section controllers on one executor, for integration tests.

Everything runs on DDS in the test's private context and ROS domain; a probe
node listens to states, commands and ground truth (ground truth only to judge
the result) and can drive heaters that have no controller, answering the
lockstep samples itself. Also where the tests that start ``photonic`` find it
and the graph configs.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
import shutil
import signal
import subprocess
from typing import Any, Callable, Iterator

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter

from photonic_chip_node.chip_node import ChipNode
from photonic_interfaces.msg import GroundTruth, HeaterCommand, Photocurrents, SectionState
from photonic_mesh.structure import make_structure
from photonic_ros import names, qos
from photonic_ros.runner import make_executor
from section_controller_node.section_controller import SectionController


CONFIG_DIR = Path(__file__).resolve().parent.parent / 'ros2_ws/src/photonic_cli/config'


def photonic() -> str:
    """Path of the ``photonic`` tool (scripts/env.sh puts it on PATH)."""
    path = shutil.which('photonic')
    assert path, 'photonic is not on PATH (source scripts/env.sh)'
    return path


def start_up(config: Path, log: Path, *extra: str) -> subprocess.Popen:
    """Start ``photonic up CONFIG --verbose`` with its output, the nodes' too, in ``log``."""
    with open(log, 'wb') as output:
        return subprocess.Popen([photonic(), 'up', str(config), '--verbose', *extra],
                                stdout=output,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def stop(process: subprocess.Popen, timeout_s: float = 60.0) -> int:
    """End ``photonic up``: SIGINT (it stops its children), SIGKILL after ``timeout_s``."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(10)
    return process.returncode


@contextmanager
def running_graph(config: Path, folder: Path) -> Iterator[subprocess.Popen]:
    """Run ``photonic up CONFIG`` for the block (output: ``folder/up.log``); it must stop clean."""
    process = start_up(config, folder / 'up.log')
    try:
        yield process
    finally:
        assert stop(process) == 0, (folder / 'up.log').read_text()[-3000:]


def up_until_locked(config: Path, log: Path, limit_s: float) -> tuple[int, str]:
    """Run ``photonic up CONFIG --until-locked LIMIT_S``; its exit code and output."""
    process = start_up(config, log, '--until-locked', str(limit_s))
    try:
        process.wait(limit_s + 60)
    finally:
        stop(process)
    return process.returncode, log.read_text()


def mvm_config(name: str, folder: Path, **parameters: Any) -> Path:
    """Copy ``config/<name>.yaml`` into ``folder``, the orchestrator's bags in folder/bags.

    ``parameters`` are further orchestrator parameters.
    """
    import yaml
    document = yaml.safe_load((CONFIG_DIR / f'{name}.yaml').read_text())
    document['orchestrator'].setdefault('parameters', {}).update(
        bag_dir=str(folder / 'bags'), **parameters)
    path = folder / f'{name}.yaml'
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def _parameters(values: dict[str, Any]) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in values.items()]


class Graph:
    """A lockstep graph: chip, controllers for ``targets``, heaters driven by the probe."""

    def __init__(self, context: Any, chip: dict[str, Any],
                 targets: dict[str, tuple[float, int]], common: dict[str, Any] | None = None,
                 driven: dict[str, Callable[[int], float]] | None = None) -> None:
        self.context = context
        self.executor = make_executor('events', context)
        kind = chip.get('chip', 'paper')
        n_modes, topology = chip.get('n_modes', 2), chip.get('topology', 'clements')
        self.structure = make_structure(kind, n_modes, topology)
        self.driven = dict(driven or {})
        self.clients: dict[str, Any] = {}  # the probe's service clients, by service name
        chip = {'startup_timeout_s': 20.0, 'lockstep_timeout_s': 5.0, 'truth_every': 1, **chip,
                'expected_sections': [*targets, *self.driven]}
        self.chip = ChipNode(context=context, parameter_overrides=_parameters(chip))
        self.controllers: dict[str, SectionController] = {}
        for section_id, (target, slope) in targets.items():
            values = {'chip': kind, 'n_modes': n_modes, 'topology': topology,
                      'target_pr': float(target), 'slope': int(slope), 'use_sim_time': True,
                      'autostart': True, 'state_every': 1, **(common or {})}
            self.controllers[section_id] = SectionController(
                section_id, context=context, parameter_overrides=_parameters(values))
        self.probe = Node('probe', context=context)
        self.states: dict[str, list[SectionState]] = {s: [] for s in targets}
        self.commands: dict[str, list[HeaterCommand]] = {s: [] for s in self.structure.section_ids}
        self.truth: GroundTruth | None = None
        for section_id in targets:
            self.probe.create_subscription(SectionState, names.section_state(section_id),
                                           self._on_state, qos.TELEMETRY)
        for section_id in self.structure.section_ids:
            self.probe.create_subscription(HeaterCommand, names.heater_command(section_id),
                                           self._on_command, qos.LOCKSTEP)
        self.probe.create_subscription(GroundTruth, names.GROUND_TRUTH, self._on_truth,
                                       qos.TELEMETRY)
        self._drive_publishers = {}
        for section_id in self.driven:
            self._drive_publishers[section_id] = self.probe.create_publisher(
                HeaterCommand, names.heater_command(section_id), qos.LOCKSTEP)
            # Read the photocurrents as the section would (the chip waits for
            # that at startup); answer each sample.
            self.probe.create_subscription(
                Photocurrents, names.PHOTOCURRENTS,
                lambda msg, s=section_id: self._answer(s, msg), qos.LOCKSTEP)
        for node in (self.chip, *self.controllers.values(), self.probe):
            self.executor.add_node(node)

    def _on_state(self, msg: SectionState) -> None:
        self.states[msg.section_id].append(msg)

    def _on_command(self, msg: HeaterCommand) -> None:
        self.commands[msg.section_id].append(msg)

    def _on_truth(self, msg: GroundTruth) -> None:
        self.truth = msg

    def _answer(self, section_id: str, msg: Photocurrents) -> None:
        voltage = float(self.driven[section_id](int(msg.sample)))
        command = HeaterCommand(sample=msg.sample, section_id=section_id,
                                heater_id=section_id, voltage_v=voltage, active=True)
        command.header.stamp = msg.header.stamp
        self._drive_publishers[section_id].publish(command)

    # Waiting -------------------------------------------------------------------------
    def spin_until(self, condition: Callable[[], bool], spin_until: Callable[..., bool],
                   timeout_s: float) -> bool:
        """Spin until ``condition`` holds or ``timeout_s`` passes."""
        return spin_until(self.executor, condition, timeout_s, 0.01)

    @property
    def sample(self) -> int:
        """The last sample the chip published (-1 before the first)."""
        return -1 if self.truth is None else int(self.truth.sample)

    def latest(self, section_id: str) -> SectionState | None:
        """Return the newest state of a section."""
        states = self.states[section_id]
        return states[-1] if states else None

    def locked(self, sections: list[str] | None = None, target: float | None = None) -> bool:
        """Every named section (default: all) reports a lock (on ``target`` if given)."""
        for section_id in sections or list(self.controllers):
            state = self.latest(section_id)
            if state is None or not state.locked:
                return False
            if target is not None and abs(state.target_pr - target) > 1e-12:
                return False
        return True

    def truth_unitary(self) -> np.ndarray:
        """Return the ground-truth matrix of the last sample."""
        assert self.truth is not None
        n = self.truth.n_modes
        return (np.array(self.truth.unitary_real) + 1j * np.array(self.truth.unitary_imag)
                ).reshape(n, n)

    def truth_phase(self, heater_id: str) -> float:
        """Return a heater's actual phase mod 2 pi."""
        assert self.truth is not None
        index = list(self.truth.heater_ids).index(heater_id)
        return float(np.mod(self.truth.heater_phases_rad[index], 2 * np.pi))

    def close(self) -> None:
        """Destroy every node (the context is the fixture's)."""
        self.executor.shutdown()
        for node in (self.chip, *self.controllers.values(), self.probe):
            node.destroy_node()
