"""``GroundTruthLog`` on stand-ins: when it subscribes, what it keeps, what it reports."""

from types import SimpleNamespace

import numpy as np
import pytest

from photonic_cli.experiment import GroundTruthLog
from photonic_ros import names


class Node:
    """Records the subscriptions made and destroyed."""

    def __init__(self) -> None:
        self.live: dict[str, object] = {}

    def create_subscription(self, kind, topic, callback, qos):
        self.live[topic] = SimpleNamespace(topic=topic, callback=callback)
        return self.live[topic]

    def destroy_subscription(self, subscription) -> bool:
        return self.live.pop(subscription.topic, None) is not None


def test_at_once_it_reads_only_the_ground_truth():
    node = Node()
    GroundTruthLog().listen(node, at_once=True)
    assert set(node.live) == {names.GROUND_TRUTH}


def test_otherwise_the_chips_first_reading_swaps_the_readings_for_the_ground_truth():
    node, log = Node(), GroundTruthLog()
    log.listen(node, at_once=False)
    assert set(node.live) == {names.PHOTOCURRENTS}
    first = node.live[names.PHOTOCURRENTS].callback
    first(object())
    assert log.first_heard is not None
    assert set(node.live) == {names.GROUND_TRUTH}   # no reading of every sample from then on
    first(object())                                 # one queued before the destroy: harmless
    assert set(node.live) == {names.GROUND_TRUTH}


def truth_message(sample, screen_powers, screen_phases, unitary):
    """Make a GroundTruth stand-in: two mesh heaters, then the output screen's heaters."""
    n = unitary.shape[0]
    return SimpleNamespace(
        sample=sample, n_modes=n, heater_ids=['mzi_c0_r0_theta', 'mzi_c0_r0_phi']
        + [f'out_r{k}_delta' for k in range(len(screen_powers))],
        heater_powers_w=[1e-3, 2e-3] + list(screen_powers),
        heater_phases_rad=[0.5, 0.6] + list(screen_phases),
        unitary_real=unitary.real.ravel().tolist(), unitary_imag=unitary.imag.ravel().tolist())


def test_the_fidelity_is_against_the_screen_off_phases_of_the_calibration():
    phases = np.array([0.0, 0.3])
    target = np.diag(np.exp(1j * np.array([0.0, 0.2])))
    # The chip's matrix carries the screen's passive phases on its outputs.
    actual = np.diag(np.exp(-1j * phases)) @ target
    log = GroundTruthLog()
    log.on_message(truth_message(10, [0.0, 0.0], phases, actual))
    log.on_message(truth_message(20, [0.0, 1e-3], [0.0, 0.9], actual))   # the screen on
    figures = log.fidelities(target, calibration_sample=15)
    assert figures['reference_sample'] == 10 and figures['sample'] == 20
    assert figures['fidelity'] == pytest.approx(1.0)
    assert 'against the screen-off reference' in log.describe(figures)
    # Without the screen's phases at the calibration the figure is unavailable, and says why.
    late = GroundTruthLog()
    late.on_message(truth_message(20, [0.0, 0.0], phases, actual))
    figures = late.fidelities(target, calibration_sample=15)
    assert figures['fidelity'] is None
    assert figures['fidelity_unavailable'] == (
        'no ground truth with the output screen off at or before the calibration sample 15 '
        '(the earliest heard was sample 20)')
    assert figures['fidelity_free_output_phases'] == pytest.approx(1.0)
    assert 'against the calibration: unavailable' in late.describe(figures)
    unlit = GroundTruthLog()
    unlit.on_message(truth_message(20, [0.0, 1e-3], phases, actual))
    assert unlit.fidelities(target, 15)['fidelity_unavailable'].endswith('(none was heard)')


def test_a_chip_without_a_screen_has_a_fidelity_with_its_output_phases():
    target = np.eye(2, dtype=complex)
    log = GroundTruthLog()
    log.on_message(truth_message(3, [], [], np.diag([1.0, 1j])))
    figures = log.fidelities(target, calibration_sample=0)
    assert figures['fidelity'] < 0.9 and 'reference_sample' not in figures
    assert figures['fidelity_free_output_phases'] == pytest.approx(1.0)
