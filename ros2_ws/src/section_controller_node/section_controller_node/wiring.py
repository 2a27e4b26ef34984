"""The detectors one section reads, renumbered into a small local array (pure).

``local_wiring`` finds a section on the chip and maps the detectors its
loop needs to their places in the chip's photocurrents message (in the
order of ``ChipStructure.detector_ids``, as ``/chip/detectors`` says); the
core's ``Measurement`` then works on that local array.
"""

from __future__ import annotations

from dataclasses import dataclass

from builtin_interfaces.msg import Time
from photonic_mesh.structure import make_structure, SectionWiring
from photonic_ros import names


@dataclass(frozen=True)
class LocalWiring:
    """The detectors one section reads, renumbered into a small local array.

    ``detector_ids`` is the local array's order; ``positions`` the place of
    each in the chip's photocurrents, which carry ``n_detectors`` currents;
    ``wiring`` is the core's ``SectionWiring`` with local indices, for
    ``Measurement``.
    """

    section_id: str
    heater_id: str
    kind: str
    sensor_detector: str
    total_detectors: tuple[str, ...]
    amplitude_detectors: tuple[str, ...]
    detector_ids: tuple[str, ...]
    positions: tuple[int, ...]
    n_detectors: int
    wiring: SectionWiring

    @property
    def input_topics(self) -> tuple[str, ...]:
        """Topics the section reads."""
        return (names.PHOTOCURRENTS,)


def local_wiring(chip: str, n_modes: int, topology: str, section_id: str) -> LocalWiring:
    """Find ``section_id`` on the chip and map its detectors to the chip's photocurrents.

    A phi section reads its own MZI's B2, C1 and C2 and the two upstream
    detectors that measure its inputs; a theta section its own MZI's; the
    psi loop the paper's A1/A2; a screen section its receiver's diodes.
    Raises ``ValueError`` naming the valid ids for an unknown section.
    """
    structure = make_structure(chip, n_modes, topology)
    section = structure.section(section_id)
    global_ids = structure.detector_ids
    order = list(dict.fromkeys([section.sensor, *section.total, *section.amplitude_detectors]))
    local = {index: position for position, index in enumerate(order)}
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
        positions=tuple(order),
        n_detectors=len(global_ids),
        wiring=wiring,
    )


def stamp_seconds(stamp: Time) -> float:
    """Seconds of a ``builtin_interfaces/Time``."""
    return stamp.sec + 1e-9 * stamp.nanosec
