"""What a program is: goal and input checks, the plan of every section, the programmed state.

No rclpy: the node hands ``Planner`` its goals and inputs as they arrive and
keeps the ``Programmed`` it builds after a successful lock.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np
from photonic_mesh.acquisition import column_plans
from photonic_mesh.structure import ChipStructure, GENERATOR_SECTION as PSI
from photonic_mesh.correction import (offset_targets, PassiveModel, phases_for,
                                      plan_device_targets, realised_phases)
from photonic_mesh.mesh import decompose, MeshPhases
from photonic_mesh.mvm import (estimated_unitary, generator_setting, generator_vector,
                               PAPER_CALIBRATION)
from photonic_mesh.programming import choose_calibration_vector, plan_targets, ProgrammingPlan
from photonic_mesh.validation import check_unitary, unit_vector


@dataclass
class ScreenSetting:
    """What the output screen is locked to: a flat input and the receiver phases wanted there."""

    vector: np.ndarray                       # the input as applied
    goal_chi: np.ndarray                     # receiver phases (offsets removed) wanted
    bias: np.ndarray                         # the correction measured on probes (rad)
    amplitudes: np.ndarray                   # each receiver ratio's swing there
    targets: dict[str, tuple[float, int]] = field(default_factory=dict)
    chi: np.ndarray | None = None            # what the receivers last read there


@dataclass
class Programmed:
    """What the mesh is programmed to (kept only after a successful lock)."""

    unitary: np.ndarray
    phases: MeshPhases
    plan: ProgrammingPlan
    receiver_offsets: np.ndarray
    locked_sample: int
    screen: ScreenSetting | None
    calibration_sample: int
    # Each column's plan when the mesh is acquired by columns, else empty.
    columns: tuple[ProgrammingPlan, ...] = ()


def input_targets(structure: ChipStructure, plan: ProgrammingPlan
                  ) -> dict[str, tuple[float, int]]:
    """Every section's (target PR, slope) of ``plan``; psi's too on the paper chip."""
    targets = {t.section_id: (t.target_pr, t.slope) for t in plan.targets}
    if structure.input_stage == 'generator':
        targets[PSI] = PAPER_CALIBRATION
    return targets


class Planner:
    """Checks goals and inputs for one chip and plans its programs."""

    ACQUISITIONS = ('global', 'columns')

    def __init__(self, structure: ChipStructure, chip_kind: str,
                 acquisition: str = 'global') -> None:
        if acquisition not in self.ACQUISITIONS:
            raise ValueError(f'acquisition is {acquisition!r}: allowed are '
                             f'{", ".join(self.ACQUISITIONS)}')
        if acquisition == 'columns' and structure.input_stage != 'modulators':
            raise ValueError('acquisition by columns needs a mesh chip: each column gets '
                             "its own input vector through the modulators, and this chip's "
                             'input comes from the psi generator')
        self.structure = structure
        self.chip_kind = chip_kind
        self.acquisition = acquisition
        self.n_modes = structure.layout.n_modes
        self.planned_on: PassiveModel | None = None   # the model the last plan used

    def validate_goal(self, goal: Any) -> tuple[np.ndarray, str]:
        """Check a programming goal; returns the matrix and topology or raises ValueError."""
        n = int(goal.n_modes)
        timeout = float(goal.timeout_s)
        if not (math.isfinite(timeout) and timeout >= 0.0):
            raise ValueError(f'timeout_s is {timeout!r}: give a time in s > 0, or 0 for the '
                             "orchestrator's lock_timeout_s")
        if n != self.n_modes:
            raise ValueError(f'n_modes is {n}, the chip has {self.n_modes} modes '
                             f'({self.chip_kind} chip)')
        topology = goal.topology or self.structure.layout.topology
        if topology not in ('clements', 'reck'):
            raise ValueError(f'unknown topology {topology!r}: allowed are clements, reck')
        if topology != self.structure.layout.topology:
            raise ValueError(f'the chip is a {self.structure.layout.topology} mesh; it cannot '
                             f'implement a {topology} decomposition')
        real, imag = np.asarray(goal.unitary_real, float), np.asarray(goal.unitary_imag, float)
        if real.size != n * n or imag.size != n * n:
            raise ValueError(f'unitary_real and unitary_imag need {n * n} values each '
                             f'(row-major {n} x {n}), got {real.size} and {imag.size}')
        matrix = (real + 1j * imag).reshape(n, n)
        return check_unitary(matrix, atol=1e-6, name='target matrix'), topology

    def plan(self, unitary: np.ndarray, topology: str, seed: int,
             passive: PassiveModel | None) -> tuple[MeshPhases, ProgrammingPlan]:
        """Decompose and plan every section's target for the calibration vector.

        With a measured mesh (``passive``, from a bring-up) the phases are
        fitted to it and the targets are what its detectors read there.
        """
        if self.structure.input_stage == 'generator':
            phases = decompose(unitary, topology)
            return phases, plan_targets(phases, generator_vector(*PAPER_CALIBRATION))
        rng = np.random.default_rng(seed)
        passive = passive if topology == self.structure.layout.topology else None
        self.planned_on = passive
        phases = phases_for(unitary, topology, passive)
        vector = choose_calibration_vector(phases, rng).vector
        if passive is None:
            return phases, plan_targets(phases, vector)
        return phases, plan_device_targets(phases, passive, vector)

    def offset(self, plan: ProgrammingPlan, columns: tuple[ProgrammingPlan, ...],
               phases: MeshPhases, measured: np.ndarray
               ) -> tuple[ProgrammingPlan, tuple[ProgrammingPlan, ...]]:
        """Move ``plan``'s and ``columns``' targets so the mesh lands on ``phases``.

        ``measured`` is the matrix the verify step measured with them locked;
        the phases the mesh really has are fitted to it on the model the
        plan used (``correction.realised_phases``, ``offset_targets``).
        """
        model = self.planned_on or PassiveModel.ideal(self.structure.layout)
        realised = realised_phases(measured, model, phases).phases
        return (offset_targets(plan, model, phases, realised),
                tuple(offset_targets(c, model, phases, realised) for c in columns))

    def column_plans(self, phases: MeshPhases) -> tuple[ProgrammingPlan, ...]:
        """Each column's plan on the model ``plan`` used; empty unless acquiring by columns."""
        if self.acquisition != 'columns':
            return ()
        model = self.planned_on or PassiveModel.ideal(self.structure.layout)
        return column_plans(phases, model)

    def check_vector(self, real: Any, imag: Any) -> np.ndarray:
        """Check a product's input vector and return it normalised; ValueError says why not."""
        real, imag = np.asarray(real, float), np.asarray(imag, float)
        if real.size != imag.size:
            raise ValueError(f'input_real has {real.size} values, input_imag {imag.size}')
        if real.size != self.n_modes:
            raise ValueError(f'the input vector has {real.size} values; the chip has '
                             f'{self.n_modes} modes')
        vector = unit_vector(real + 1j * imag, self.n_modes, 'input vector')
        if self.structure.input_stage == 'generator':
            generator_setting(vector)
        return vector

    def estimate_unitary(self, plan: ProgrammingPlan, prs: dict[str, float]) -> np.ndarray:
        """Estimate the mesh (no screen) from the sections' measured PRs."""
        slopes = {t.section_id: t.slope for t in plan.targets}
        return estimated_unitary(self.structure.layout, plan.calibration_vector, prs, slopes)
