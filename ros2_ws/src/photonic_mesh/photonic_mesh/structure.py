"""What a chip is made of, before any device parameter: heaters, detectors, section wiring.

Ids (0-based, row 0 the top waveguide): heaters and their sections
``mzi_c<col>_r<row>_phi|theta``, the input generator's ``gen_r0_psi`` and
the output screen's ``out_r<m>_delta``; detectors ``in_r<m>`` (input
waveguides), ``gen_r0_a1|a2`` (the paper's A1/A2), ``mzi_c<col>_r<row>_b2|c1|c2``
and ``rx_r<m>_gp|gm|hp|hm`` for the receiver between outputs m and m+1.
``chip.Chip`` gives a structure its seeded device and physics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .mesh import MeshLayout, mesh_layout

# The paper chip's input generator section (its psi heater sets the input vector).
GENERATOR_SECTION = 'gen_r0_psi'
# A coherent receiver's four photodiodes, ``rx_r<m>_<diode>``, in detector order.
RECEIVER_DIODES = ('gp', 'gm', 'hp', 'hm')


@dataclass(frozen=True)
class Heater:
    """One heater: ``kind`` is psi, phi, theta or screen; ``x, y`` in pitches."""

    heater_id: str
    kind: str
    site: int
    x: float
    y: float


@dataclass(frozen=True)
class SectionWiring:
    """The detectors one section's loop reads (never ground truth).

    ``sensor / (total[0] + total[1])`` is its PR. ``amplitude_detectors``
    gives the amplitude of its sinusoid: for a phi section the two detectors
    upstream that measure its inputs (``sqrt(P1 P2)/(P1 + P2)``), for a
    theta section its own B2, C1, C2 (``sqrt(P_B2 (P_T - P_B2))/P_T``), for
    the psi loop none (fed from one port, the amplitude is 1/2).
    """

    section_id: str
    kind: str
    heater: int
    sensor: int
    total: tuple[int, int]
    amplitude_detectors: tuple[int, ...]


@dataclass(frozen=True)
class ChipStructure:
    """What a chip has and where, with no device parameters: heaters, detectors, sections.

    Controllers use it to find the detectors their section reads; the
    simulator uses it to lay out its arrays. Detectors are grouped by the
    topic that carries them (``detector_group``).
    """

    layout: MeshLayout
    input_stage: str
    heaters: tuple[Heater, ...]
    detector_ids: tuple[str, ...]
    n_transparent: int
    sections: tuple[SectionWiring, ...]
    screen_sections: tuple[SectionWiring, ...] = ()

    @property
    def heater_ids(self) -> tuple[str, ...]:
        """Ids of all heaters, in array order."""
        return tuple(h.heater_id for h in self.heaters)

    @property
    def section_ids(self) -> tuple[str, ...]:
        """Ids of the sections that lock a PR from the calibration vector (psi, phi, theta)."""
        return tuple(s.section_id for s in self.sections)

    @property
    def all_sections(self) -> tuple[SectionWiring, ...]:
        """Every heater with a local loop: the PR sections, then the output screen's."""
        return self.sections + self.screen_sections

    @property
    def all_section_ids(self) -> tuple[str, ...]:
        """Ids of ``all_sections``: what the graph runs one controller for."""
        return tuple(s.section_id for s in self.all_sections)

    @property
    def screen_section_ids(self) -> tuple[str, ...]:
        """Ids of the output screen's sections, ``out_r<m+1>_delta`` locking ``rx_r<m>``."""
        return tuple(s.section_id for s in self.screen_sections)

    def section(self, section_id: str) -> SectionWiring:
        """Return the wiring of one section; ``ValueError`` naming the valid ids."""
        for wiring in self.all_sections:
            if wiring.section_id == section_id:
                return wiring
        raise ValueError(f'no section {section_id!r} on this chip; sections are '
                         f'{", ".join(self.all_section_ids)}')

    @property
    def output_detectors(self) -> tuple[str, ...]:
        """Detector measuring each output mode: the last C detector on its waveguide."""
        last = [f'in_r{m}' for m in range(self.layout.n_modes)]
        for site in self.layout.sites:
            last[site.row], last[site.row + 1] = f'{site.name}_c1', f'{site.name}_c2'
        return tuple(last)

    @property
    def receiver_ids(self) -> tuple[str, ...]:
        """Coherent receivers, ``rx_r<m>`` between outputs m and m+1."""
        return tuple(dict.fromkeys(d.rsplit('_', 1)[0] for d in self.detector_ids
                                   if d.startswith('rx_r')))

    def reading_indices(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Return the indices in ``detector_ids`` of the output detectors and receiver diodes.

        The second is ``(n_receivers, 4)``: the diodes of ``RECEIVER_DIODES`` per receiver.
        """
        slot = {d: k for k, d in enumerate(self.detector_ids)}
        return (np.array([slot[d] for d in self.output_detectors], dtype=np.int64),
                np.array([[slot[f'{r}_{k}'] for k in RECEIVER_DIODES]
                          for r in self.receiver_ids], dtype=np.int64).reshape(-1, 4))

    def detector_groups(self) -> dict[str, tuple[int, ...]]:
        """Detector indices by group, in detector order: each detector in its own group."""
        groups: dict[str, list[int]] = {}
        for index, detector_id in enumerate(self.detector_ids):
            groups.setdefault(detector_group(detector_id), []).append(index)
        return {group: tuple(indices) for group, indices in groups.items()}


def detector_group(detector_id: str) -> str:
    """Group (and topic name part) of a detector: ``inputs``, ``receivers`` or its MZI."""
    if detector_id.startswith('in_r'):
        return 'inputs'
    if detector_id.startswith('rx_r'):
        return 'receivers'
    return detector_id.rsplit('_', 1)[0]


def chip_structure(layout: MeshLayout, input_stage: str = 'modulators',
                   output_screen: bool = True) -> ChipStructure:
    """Heaters, detectors and section wiring of a chip built around ``layout``."""
    if input_stage not in ('modulators', 'generator'):
        raise ValueError(f'unknown input stage {input_stage!r}: allowed are '
                         'modulators, generator')
    if input_stage == 'generator' and layout.n_modes != 2:
        raise ValueError('the generator input stage feeds 2 modes only')
    n_modes = layout.n_modes
    heaters = []
    if input_stage == 'generator':
        heaters.append(Heater(GENERATOR_SECTION, 'psi', -1, -1.0, 0.0))
    for index, site in enumerate(layout.sites):
        heaters.append(Heater(f'{site.name}_phi', 'phi', index, 2.0 * site.column,
                              site.row + 1.0))
        heaters.append(Heater(f'{site.name}_theta', 'theta', index,
                              2.0 * site.column + 1.0, float(site.row)))
    if output_screen:
        x = 2.0 * layout.n_columns
        heaters += [Heater(f'out_r{m}_delta', 'screen', -1, x, float(m)) for m in range(n_modes)]
    heater_index = {h.heater_id: i for i, h in enumerate(heaters)}
    ids: list[str] = []
    sections = []
    if input_stage == 'generator':
        ids += ['gen_r0_a1', 'gen_r0_a2']
        sections.append(SectionWiring(GENERATOR_SECTION, 'psi', heater_index[GENERATOR_SECTION], 0,
                                      (0, 1), ()))
    else:
        ids += [f'in_r{m}' for m in range(n_modes)]
    last_on_mode = list(range(n_modes))
    for site in layout.sites:
        b2, c1, c2 = len(ids), len(ids) + 1, len(ids) + 2
        ids += [f'{site.name}_b2', f'{site.name}_c1', f'{site.name}_c2']
        upstream = (last_on_mode[site.row], last_on_mode[site.row + 1])
        sections.append(SectionWiring(f'{site.name}_phi', 'phi', heater_index[f'{site.name}_phi'],
                                      b2, (c1, c2), upstream))
        sections.append(SectionWiring(f'{site.name}_theta', 'theta',
                                      heater_index[f'{site.name}_theta'], c1, (c1, c2),
                                      (b2, c1, c2)))
        last_on_mode[site.row], last_on_mode[site.row + 1] = c1, c2
    n_transparent = len(ids)
    screen = []
    for m in range(n_modes - 1):
        gp, gm = len(ids), len(ids) + 1
        ids += [f'rx_r{m}_{k}' for k in RECEIVER_DIODES]
        if output_screen:
            # Heater m+1 moves chi_m = arg y_m - arg y_{m+1} by +delta_{m+1};
            # out_r0_delta stays off, the outputs' common phase.
            heater = f'out_r{m + 1}_delta'
            screen.append(SectionWiring(heater, 'screen', heater_index[heater], gp, (gp, gm),
                                        (last_on_mode[m], last_on_mode[m + 1])))
    return ChipStructure(layout, input_stage, tuple(heaters), tuple(ids), n_transparent,
                         tuple(sections), tuple(screen))


def paper_structure() -> ChipStructure:
    """Describe the paper's chip (Fig. 4): psi generator, one gate, one receiver."""
    return chip_structure(mesh_layout(2, 'clements'), 'generator', output_screen=False)


def mesh_structure(n_modes: int, topology: str = 'clements') -> ChipStructure:
    """Describe an N x N chip: modulators, mesh, output phase screen, receivers."""
    return chip_structure(mesh_layout(n_modes, topology))


CHIP_KINDS = ('paper', 'mesh')


def make_structure(chip: str, n_modes: int = 2, topology: str = 'clements') -> ChipStructure:
    """Return the structure of the ``paper`` chip or of an ``n_modes`` ``mesh`` chip."""
    if chip == 'paper':
        return paper_structure()
    if chip == 'mesh':
        return mesh_structure(n_modes, topology)
    raise ValueError(f'unknown chip {chip!r}: allowed are {", ".join(CHIP_KINDS)}')
