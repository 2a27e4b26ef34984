"""The chip node under test with its observer and fake controllers (no tests here)."""

from functools import partial
from pathlib import Path
import time
from types import SimpleNamespace

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from photonic_chip_node.chip_node import ChipNode
from photonic_interfaces.msg import (DetectorLayout, GroundTruth, HeaterCommand,
                                     Photocurrents, ReceiverReadings)
from photonic_ros import names, qos
from photonic_ros.runner import make_executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

PAPER_VOLTAGES = {'gen_r0_psi': 3.0, 'mzi_c0_r0_phi': 4.0, 'mzi_c0_r0_theta': 5.0}
NOMINAL_RESISTANCE_OHM = 500.0
ROOT = Path(__file__).resolve().parent.parent


class Observer(Node):
    """Records everything the chip publishes and calls its services.

    ``readings`` keeps each detector group's part of the chip's photocurrents.
    """

    def __init__(self, context, structure):
        super().__init__('observer', context=context)
        self._indices = {g: indices for g, indices in structure.detector_groups().items()
                         if g != 'receivers'}
        self.groups = list(self._indices)
        self.readings = {group: [] for group in self.groups}
        self.photocurrents, self.layouts = [], []
        self.receivers, self.truth, self.clock, self.diagnostics = [], [], [], []
        self.received_s = []
        self.create_subscription(Photocurrents, names.PHOTOCURRENTS, self._on_reading,
                                 qos.LOCKSTEP)
        self.create_subscription(DetectorLayout, names.DETECTORS, self.layouts.append,
                                 qos.LATCHED)
        self.create_subscription(ReceiverReadings, names.RECEIVERS, self.receivers.append,
                                 qos.LOCKSTEP)
        self.create_subscription(GroundTruth, names.GROUND_TRUTH, self._on_truth, qos.TELEMETRY)
        self.create_subscription(Clock, names.CLOCK, self.clock.append, qos.LOCKSTEP)
        self.create_subscription(DiagnosticArray, names.DIAGNOSTICS, self.diagnostics.append,
                                 qos.TELEMETRY)

    def _on_reading(self, message):
        self.photocurrents.append(message)
        for group, indices in self._indices.items():
            self.readings[group].append(SimpleNamespace(
                sample=message.sample, laser_on=message.laser_on, header=message.header,
                currents_a=[message.currents_a[i] for i in indices]))

    def _on_truth(self, message):
        self.truth.append(message)
        self.received_s.append(time.monotonic())

    def latest(self):
        return self.truth[-1].sample if self.truth else -1

    def truth_of(self, sample):
        return next(m for m in self.truth if m.sample == sample)

    def reading_of(self, group, sample):
        return next(m for m in self.readings[group] if m.sample == sample)

    def has_sample(self, sample):
        return (any(m.sample == sample for m in self.truth)
                and all(any(m.sample == sample for m in self.readings[g]) for g in self.groups)
                and any(m.sample == sample for m in self.receivers))


class FakeController(Node):
    """Answers each lockstep sample of its sections with fixed voltages.

    Like a section controller each section subscribes to the chip's
    photocurrents; with ``auto`` it answers each sample's reading.
    """

    def __init__(self, context, structure, voltages, auto=True, read=True):
        super().__init__('fake_controller', context=context)
        self.voltages = dict(voltages)
        self.auto = auto
        self.silent = set()   # sections that read but do not answer
        self.seen = {s: -1 for s in self.voltages}
        self.publishers_ = {s: self.create_publisher(HeaterCommand, names.heater_command(s),
                                                     qos.LOCKSTEP) for s in self.voltages}
        if read:
            self.read_chip()

    def read_chip(self):
        for section in self.voltages:
            self.create_subscription(Photocurrents, names.PHOTOCURRENTS,
                                     partial(self._on_reading, section), qos.LOCKSTEP)

    def _on_reading(self, section, message):
        self.seen[section] = message.sample
        if self.auto and section not in self.silent:
            self.answer(section, message.sample)

    def has_read(self, section, sample):
        return self.seen[section] == sample

    def latest(self):
        return min(self.seen.values())

    def answer(self, section, sample, voltage=None):
        volts = self.voltages[section] if voltage is None else voltage
        self.publishers_[section].publish(HeaterCommand(
            sample=sample, section_id=section, heater_id=section, voltage_v=volts,
            power_w=volts ** 2 / NOMINAL_RESISTANCE_OHM, active=True))

    def answer_all(self, sample):
        for section in self.voltages:
            self.answer(section, sample)


class Graph:
    """An executor and the nodes of one test, torn down at the end."""

    def __init__(self, context, spin_until):
        self.context = context
        self.executor = make_executor('events', context)
        self.nodes = []
        self._spin_until = spin_until

    def add(self, node):
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def chip(self, **parameters):
        parameters = {'truth_every': 1, **parameters}   # the tests read every sample's truth
        overrides = [Parameter(name, value=value) for name, value in parameters.items()]
        return self.add(ChipNode(context=self.context, parameter_overrides=overrides))

    def until(self, condition, timeout_s=10.0, step_s=0.02):
        return self._spin_until(self.executor, condition, timeout_s, step_s)

    def spin_for(self, duration_s):
        self.until(lambda: False, duration_s)

    def call(self, client, request, timeout_s=5.0):
        assert self.until(client.service_is_ready, timeout_s), f'{client.srv_name} not ready'
        future = client.call_async(request)
        assert self.until(future.done, timeout_s), f'{client.srv_name} did not answer'
        return future.result()

    def remove_all(self):
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.nodes = []

    def close(self):
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()


def stamp_ns(stamp):
    return stamp.sec * 10 ** 9 + stamp.nanosec


def unitary_of(truth):
    n = truth.n_modes
    return (np.array(truth.unitary_real) + 1j * np.array(truth.unitary_imag)).reshape(n, n)
