"""The chip's messages of one sample: detector groups, receivers and ground truth.

Pure: built once from the chip's structure and refilled from each step's
currents; the node only publishes them.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
import numpy as np
from photonic_interfaces.msg import GroundTruth, Photocurrents, ReceiverReadings
from photonic_mesh.chip import Chip
from photonic_mesh.structure import ChipStructure
from photonic_ros.receivers import RECEIVER_FIELDS


class SampleMessages:
    """Photocurrents of every detector group and the receivers' readings of a sample.

    ``groups`` lists the detector groups in publication order (the
    receivers, which have a message of their own, are not among them).
    """

    def __init__(self, structure: ChipStructure) -> None:
        ids = structure.detector_ids
        # One message per group, refilled every sample (publish copies it); a
        # group also carries the detectors its sections read from upstream.
        self._groups = {
            group: (np.array(indices, dtype=np.int64),
                    Photocurrents(detector_ids=[ids[i] for i in indices]))
            for group, indices in structure.reading_groups().items() if group != 'receivers'}
        receivers: dict[str, dict[str, int]] = {}
        for index in structure.detector_groups().get('receivers', ()):
            receiver_id, diode = ids[index].rsplit('_', 1)
            receivers.setdefault(receiver_id, {})[diode] = index
        self._receiver_ids = list(receivers)
        self._receiver_fields = [
            (field, np.array([receivers[r][diode] for r in receivers], dtype=np.int64))
            for diode, field in RECEIVER_FIELDS]

    @property
    def groups(self) -> tuple[str, ...]:
        """Return the detector groups with a Photocurrents message each."""
        return tuple(self._groups)

    def group(self, group: str, currents: np.ndarray, sample: int, laser_on: bool,
              stamp: Time) -> Photocurrents:
        """Return ``group``'s message of a sample, refilled from the chip's ``currents``."""
        indices, message = self._groups[group]
        message.sample = sample
        message.laser_on = laser_on
        message.currents_a = currents[indices].tolist()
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
