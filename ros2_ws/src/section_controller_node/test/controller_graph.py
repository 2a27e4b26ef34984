"""A test-side lockstep paper chip and the graph the controller tests run (no tests here)."""

from __future__ import annotations

from pathlib import Path
import time

from builtin_interfaces.msg import Time
import numpy as np
from photonic_interfaces.msg import HeaterCommand, Photocurrents, SectionState
from photonic_mesh.chip import make_chip
from photonic_mesh.profiles import IDEAL
from photonic_ros import names, qos
from photonic_ros.runner import make_executor
import rclpy
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from section_controller_node.section_controller import SectionController

PACKAGE_ROOT = Path(__file__).resolve().parent.parent
PAPER_TARGETS = {'gen_r0_psi': (0.5, 1), 'mzi_c0_r0_phi': (0.2061, 1),
                 'mzi_c0_r0_theta': (0.6836, 1)}
SAMPLE_TIMEOUT_S = 5.0
DT_S = 1e-3


def stamp(sample: int, dt_s: float = DT_S) -> Time:
    nanoseconds = round(sample * dt_s * 1e9)
    return Time(sec=nanoseconds // 10 ** 9, nanosec=nanoseconds % 10 ** 9)


def wrapped_phase(chip, heater_id):
    return float(np.mod(chip.truth().heater_phases[chip.heater_ids.index(heater_id)],
                        2 * np.pi))


class FakePaperChip:
    """The core's paper chip behind /chip/photocurrents, stepped in lockstep."""

    def __init__(self, context, executor, spin_until, sections, seed=0, dark_samples=3,
                 profile=IDEAL):
        self.node = rclpy.create_node('fake_chip', namespace='/chip', context=context)
        self.executor, self.spin_until = executor, spin_until
        self.chip = make_chip('paper', 2, 'clements', profile, np.random.default_rng(seed))
        self.publisher = self.node.create_publisher(Photocurrents, names.PHOTOCURRENTS,
                                                    qos.LOCKSTEP)
        self.sections = list(sections)
        self.commands: dict[int, dict[str, HeaterCommand]] = {}
        self.subscriptions = [self.node.create_subscription(
            HeaterCommand, names.heater_command(section_id), self._on_command, qos.LOCKSTEP)
            for section_id in self.sections]
        self.voltages = np.zeros(len(self.chip.heater_ids))
        self.dark_samples = dark_samples
        self.sample = -1
        executor.add_node(self.node)

    def _on_command(self, msg):
        self.commands.setdefault(msg.sample, {})[msg.section_id] = msg

    def wait_for_controllers(self, timeout_s=10.0):
        """Wait until the controllers read the photocurrents and publish commands."""
        def matched():
            return (self.publisher.get_subscription_count() >= len(self.sections)
                    and all(s.get_publisher_count() > 0 for s in self.subscriptions))
        assert self.spin_until(self.executor, matched, timeout_s, 0.02), 'discovery timed out'

    def publish_next(self):
        """Step the chip with the voltages in force and publish the next sample."""
        self.sample += 1
        self.chip.laser_on = self.sample >= self.dark_samples
        currents = self.chip.step(self.voltages, DT_S)
        msg = Photocurrents(sample=self.sample, laser_on=self.chip.laser_on,
                            currents_a=currents.tolist())
        msg.header.stamp = stamp(self.sample)
        self.publisher.publish(msg)
        return self.sample

    def step(self):
        """Publish one sample, wait for every section's answer, apply the voltages."""
        sample = self.publish_next()
        answered = self.spin_until(
            self.executor, lambda: len(self.commands.get(sample, {})) == len(self.sections),
            SAMPLE_TIMEOUT_S, 0.01)
        assert answered, (f'sample {sample}: answers from '
                          f'{sorted(self.commands.get(sample, {}))} of {self.sections}')
        answers = self.commands[sample]
        for section_id, command in answers.items():
            assert command.header.stamp == stamp(sample)
            self.voltages[self.chip.heater_ids.index(command.heater_id)] = command.voltage_v
        return answers


class Graph:
    """Controllers, a fake chip and state listeners on one executor (torn down by close)."""

    def __init__(self, context, spin_until, targets=PAPER_TARGETS, seed=0, configure=True,
                 activate=True, chip_profile=IDEAL, **overrides):
        self.context, self.spin_until = context, spin_until
        self.executor = make_executor('events', context)
        rng = np.random.default_rng(seed)
        self.controllers = {}
        overrides = {'state_every': 1, **overrides}   # the tests read every sample's state
        for section_id, (target, slope) in targets.items():
            parameters = [Parameter('chip', value='paper'),
                          Parameter('target_pr', value=target), Parameter('slope', value=slope),
                          Parameter('initial_power_w', value=float(rng.uniform(0.0, 0.2)))]
            parameters += [Parameter(name, value=value) for name, value in overrides.items()]
            node = SectionController(section_id, context=context,
                                     parameter_overrides=parameters)
            self.controllers[section_id] = node
            self.executor.add_node(node)
        self.chip = FakePaperChip(context, self.executor, spin_until, targets, seed=seed,
                                  profile=chip_profile)
        self.listener = rclpy.create_node('listener', context=context)
        self.executor.add_node(self.listener)
        self.states: dict[str, SectionState] = {}
        self.listener_nodes: list = []  # more nodes a test adds, destroyed by close
        for section_id in targets:
            self.listener.create_subscription(
                SectionState, names.section_state(section_id),
                lambda msg: self.states.__setitem__(msg.section_id, msg), qos.TELEMETRY)
        if configure:
            for node in self.controllers.values():
                assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
            if activate:
                for node in self.controllers.values():
                    assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
            self.chip.wait_for_controllers()

    def spin(self, condition, timeout_s=5.0):
        return self.spin_until(self.executor, condition, timeout_s, 0.01)

    def run_until_locked(self, max_samples=400, timeout_s=60.0):
        """Step until every section reports a lock on the sample just answered.

        Fails at once if a sample's states do not all arrive, and after
        ``timeout_s`` of wall time in all.
        """
        deadline = time.monotonic() + timeout_s
        for _ in range(max_samples):
            self.chip.step()
            sample = self.chip.sample
            arrived = self.spin(lambda: all(s.sample == sample for s in self.states.values())
                                and len(self.states) == len(self.controllers), 2.0)
            assert arrived, (f'sample {sample}: states of '
                             f'{sorted(s for s, m in self.states.items() if m.sample == sample)}'
                             f' of {sorted(self.controllers)} within 2 s')
            if all(state.locked and state.sample == sample for state in self.states.values()):
                return sample
            assert time.monotonic() < deadline, f'not locked within {timeout_s} s'
        return None

    def close(self):
        self.executor.shutdown()
        for node in [*self.controllers.values(), self.chip.node, self.listener,
                     *self.listener_nodes]:
            node.destroy_node()


def call(graph, client, request, timeout_s=5.0):
    assert graph.spin(client.service_is_ready, timeout_s), f'{client.srv_name} not available'
    future = client.call_async(request)
    assert graph.spin(future.done, timeout_s), f'{client.srv_name} did not answer'
    return future.result()
