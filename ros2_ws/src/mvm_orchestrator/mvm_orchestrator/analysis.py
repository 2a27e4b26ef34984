"""The orchestrator's arithmetic on raw readings, shared by the node and bag replays.

No rclpy: the node feeds it the monitor's averages, a replay the readings a
bag holds (``RunReadings``), so a recorded run's metrics can be recomputed
from the raw photocurrents and compared with what the run reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from photonic_mesh.mvm import power_ratios, product_result, ProductResult, receiver_offsets
from photonic_mesh.mzi import receiver_chi
from photonic_mesh.verify import ReceiverFit


@dataclass
class Reading:
    """Averaged output readings of consecutive samples (dark not subtracted)."""

    outputs_a: np.ndarray            # (n_modes,) output detector currents
    receivers_a: np.ndarray          # (4, n_receivers) g+, g-, h+, h- currents
    first_sample: int
    last_sample: int
    count: int
    # Every transparent detector, in the structure's order, when the monitor
    # watches them all (``all_detectors``); else empty.
    detectors_a: np.ndarray = field(default_factory=lambda: np.zeros(0))


def measure(outputs_a: np.ndarray, receivers_a: np.ndarray, dark_outputs_a: np.ndarray,
            dark_receivers_a: np.ndarray, fit: ReceiverFit | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """Output power ratios and raw receiver phases from mean currents and darks.

    The phases are Eq. 4's, or with ``fit`` (the verify step's) read through
    each receiver's fitted constants.
    """
    outputs = np.asarray(outputs_a) - dark_outputs_a
    ratios = power_ratios(outputs)
    rx = np.asarray(receivers_a) - dark_receivers_a
    if not rx.shape[1]:
        return ratios, np.zeros(0)
    if fit is not None:
        return ratios, fit.phases(outputs, rx.T)
    return ratios, np.asarray(receiver_chi(rx[0], rx[1], rx[2], rx[3]), dtype=float)


@dataclass(frozen=True)
class RunReadings:
    """Every complete sample of a run: output detectors and receivers, per sample."""

    samples: np.ndarray      # (k,) sample numbers
    laser_on: np.ndarray     # (k,)
    outputs_a: np.ndarray    # (k, n_modes)
    receivers_a: np.ndarray  # (k, 4, n_receivers): g+, g-, h+, h-

    def dark(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean of the laser-off samples (what the orchestrator subtracts)."""
        off = ~self.laser_on
        if not off.any():
            raise ValueError('the run has no laser-off samples to take dark currents from')
        return self.outputs_a[off].mean(axis=0), self.receivers_a[off].mean(axis=0)

    def measure(self, first: int, last: int) -> tuple[np.ndarray, np.ndarray]:
        """Ratios and raw receiver phases of the lit samples ``first..last``."""
        window = (self.samples >= first) & (self.samples <= last) & self.laser_on
        if not window.any():
            raise ValueError(f'no lit samples between {first} and {last}')
        return measure(self.outputs_a[window].mean(axis=0),
                       self.receivers_a[window].mean(axis=0), *self.dark())


def replay_products(run: RunReadings, unitary: np.ndarray, calibration: tuple[int, int],
                    known_chi: np.ndarray, products: list[tuple[np.ndarray, int, int]]
                    ) -> tuple[np.ndarray, list[ProductResult]]:
    """Receiver offsets from the calibration window, then every product from its window.

    ``products`` holds (applied input, first sample, last sample) per product.
    """
    _, chi = run.measure(*calibration)
    offsets = receiver_offsets(chi[None, :], known_chi)
    results = []
    for applied, first, last in products:
        ratios, chi = run.measure(first, last)
        results.append(product_result(unitary, applied, ratios, chi - offsets))
    return offsets, results
