"""The chip's messages of one sample: photocurrents, receivers and ground truth.

Pure: built once from the chip's structure and refilled from each step's
currents; the node only publishes them.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
import numpy as np
from photonic_interfaces.msg import DetectorLayout, GroundTruth, Photocurrents, ReceiverReadings
from photonic_mesh.chip import Chip
from photonic_mesh.structure import ChipStructure
from photonic_ros.receivers import RECEIVER_FIELDS


class SampleMessages:
    """The chip's photocurrents message and the receivers' readings of a sample.

    ``layout`` names the photocurrents' detectors, in their order (latched).
    """

    def __init__(self, structure: ChipStructure) -> None:
        self.layout = DetectorLayout(detector_ids=list(structure.detector_ids))
        self._photocurrents = Photocurrents()  # refilled every sample: publish copies it
        self._receiver_ids = list(structure.receiver_ids)
        diodes = structure.reading_indices()[1]   # a column per diode, RECEIVER_FIELDS' order
        self._receiver_fields = [(field, diodes[:, k])
                                 for k, (_, field) in enumerate(RECEIVER_FIELDS)]

    def photocurrents(self, currents: np.ndarray, sample: int, laser_on: bool,
                      stamp: Time) -> Photocurrents:
        """Return the sample's photocurrents message, refilled from the chip's ``currents``."""
        message = self._photocurrents
        message.sample = sample
        message.laser_on = laser_on
        message.currents_a = currents.tolist()
        message.header.stamp = stamp
        return message

    def receivers(self, currents: np.ndarray, sample: int, laser_on: bool,
                  stamp: Time) -> ReceiverReadings:
        """Return the receivers' readings of a sample from the chip's ``currents``."""
        readings = ReceiverReadings(
            sample=sample, laser_on=laser_on, receiver_ids=self._receiver_ids,
            **{field: currents[indices].tolist() for field, indices in self._receiver_fields})
        readings.header.stamp = stamp
        return readings


def truth_message(chip: Chip, sample: int, stamp: Time) -> GroundTruth:
    """Return the chip's ground truth (phases, powers, unitary, fields) as a message."""
    truth = chip.truth()
    unitary = truth.unitary.ravel()  # row-major
    message = GroundTruth(
        sample=sample, heater_ids=list(chip.heater_ids),
        heater_phases_rad=truth.heater_phases.tolist(),
        heater_powers_w=truth.heater_powers_w.tolist(), n_modes=chip.n_modes,
        unitary_real=unitary.real.tolist(), unitary_imag=unitary.imag.tolist(),
        input_fields_real=truth.input_fields.real.tolist(),
        input_fields_imag=truth.input_fields.imag.tolist(),
        output_fields_real=truth.output_fields.real.tolist(),
        output_fields_imag=truth.output_fields.imag.tolist())
    message.header.stamp = stamp
    return message
