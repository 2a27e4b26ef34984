"""The detectors one section reads, renumbered into a small local array (pure).

``local_wiring`` finds a section on the chip and maps the detectors its
loop needs to the photocurrent groups that carry them; the core's
``Measurement`` then works on that local array.
"""

from __future__ import annotations

from dataclasses import dataclass

from builtin_interfaces.msg import Time
from photonic_interfaces.msg import Photocurrents, ReceiverReadings
from photonic_mesh.structure import make_structure, SectionWiring
from photonic_ros import names
from photonic_ros.receivers import RECEIVER_FIELDS


@dataclass(frozen=True)
class LocalWiring:
    """The detectors one section reads, renumbered into a small local array.

    ``detector_ids`` is the local array's order; ``groups`` maps each
    photocurrent group the section subscribes to onto the pairs
    ``(local index, detector id)`` it takes from that group; ``wiring`` is
    the core's ``SectionWiring`` with local indices, for ``Measurement``.
    """

    section_id: str
    heater_id: str
    kind: str
    sensor_detector: str
    total_detectors: tuple[str, ...]
    amplitude_detectors: tuple[str, ...]
    detector_ids: tuple[str, ...]
    groups: dict[str, tuple[tuple[int, str], ...]]
    wiring: SectionWiring

    @property
    def input_topics(self) -> tuple[str, ...]:
        """Topics of the groups, in subscription order."""
        return tuple(group_topic(group) for group in self.groups)


def group_topic(group: str) -> str:
    """Topic carrying a detector group: the receivers have their own message."""
    return names.RECEIVERS if group == 'receivers' else names.photocurrents(group)


def receiver_photocurrents(msg: ReceiverReadings) -> Photocurrents:
    """Repack a receivers' reading as one Photocurrents group (ids ``rx_r<m>_gp`` ...)."""
    diodes = [(diode, getattr(msg, field)) for diode, field in RECEIVER_FIELDS]
    ids = [f'{r}_{d}' for d, _ in diodes for r in msg.receiver_ids]
    currents = [float(v) for _, values in diodes for v in values]
    return Photocurrents(header=msg.header, sample=msg.sample, laser_on=msg.laser_on,
                         detector_ids=ids, currents_a=currents)


def local_wiring(chip: str, n_modes: int, topology: str, section_id: str) -> LocalWiring:
    """Find ``section_id`` on the chip and map its detectors to (group, detector id).

    A phi section reads its own MZI's B2, C1 and C2 and the two upstream
    detectors that measure its inputs, all from its MZI's group (which carries
    them: ``ChipStructure.section_groups``); a theta section its own MZI's group;
    the psi loop the paper's A1/A2 (group ``gen_r0``). Raises ``ValueError``
    naming the valid ids for an unknown section.
    """
    structure = make_structure(chip, n_modes, topology)
    section = structure.section(section_id)
    global_ids = structure.detector_ids
    order = list(dict.fromkeys([section.sensor, *section.total, *section.amplitude_detectors]))
    local = {index: position for position, index in enumerate(order)}
    groups = {group: tuple((local[i], global_ids[i]) for i in indices)
              for group, indices in structure.section_groups(section).items()}
    wiring = SectionWiring(section.section_id, section.kind, 0, local[section.sensor],
                           (local[section.total[0]], local[section.total[1]]),
                           tuple(local[i] for i in section.amplitude_detectors))
    return LocalWiring(
        section_id=section.section_id,
        heater_id=structure.heaters[section.heater].heater_id,
        kind=section.kind,
        sensor_detector=global_ids[section.sensor],
        total_detectors=tuple(global_ids[i] for i in section.total),
        amplitude_detectors=tuple(global_ids[i] for i in section.amplitude_detectors),
        detector_ids=tuple(global_ids[i] for i in order),
        groups=groups,
        wiring=wiring,
    )


def stamp_seconds(stamp: Time) -> float:
    """Seconds of a ``builtin_interfaces/Time``."""
    return stamp.sec + 1e-9 * stamp.nanosec
