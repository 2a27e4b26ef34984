"""The program action's work over the graph: lock, calibrate, lock the screen, verify, refine.

``program_mesh`` runs a planned unitary onto the mesh and returns what the
action reports; the node keeps the goal handling (claim, feedback, cancel
and preemption). No rclpy: the procedure drives a ``GraphClient``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, TYPE_CHECKING

import numpy as np
from photonic_interfaces.action import ProgramMesh
from photonic_mesh.acquisition import ColumnAcquisition
from photonic_mesh.mesh import MeshPhases
from photonic_mesh.metrics import fidelity, fidelity_free_output_phases
from photonic_mesh.programming import ProgrammingPlan
from photonic_mesh.verify import Verification

from .acquisition import lock_mesh
from .calibration import calibrate_receivers, lock_screen, relock
from .errors import OrchestratorError
from .planning import Planner, Programmed
from .verification import output_phased, Probed, verify_mesh

if TYPE_CHECKING:
    from .graph import GraphClient


@dataclass(frozen=True)
class ProgramOutcome:
    """A successful program: the programmed state and what the result reports."""

    programmed: Programmed
    samples_to_lock: int
    estimated_fidelity: float
    estimated_fidelity_free_output_phases: float
    verified: Verification | None
    # Passes of the acquisition by columns (0: every loop at once).
    acquisition_passes: int = 0
    # The fidelity measured (output phases free) by each verify step, in order,
    # and how many refinement passes were kept.
    measured_fidelities: tuple[float, ...] = ()
    refinements_kept: int = 0
    # Why the refinement stopped short of refine_passes, if it did: a pass undone
    # before it could be measured, or none needed.
    refinement_note: str = ''


async def program_mesh(graph: GraphClient, planner: Planner, unitary: np.ndarray,
                       phases: MeshPhases, plan: ProgrammingPlan, timeout_s: float,
                       goal: object, on_slice: Callable[[], None]) -> ProgramOutcome:
    """Lock ``plan``, calibrate the receivers, lock the screen and verify (mesh chips).

    After the verify step come the refinement passes (``refine``); then the
    screen is locked again, moved by each receiver's mean phase error over
    the probes (``Probed.bias``), and the estimate is the measured matrix
    with the output phases read then. ``on_slice`` publishes the feedback
    while the mesh locks.
    """
    graph.changed_at = -1  # a chip started again counts from 0
    graph.receiver_fit = None  # Eq. 4 until this program's verify step fits the receivers
    # A large graph's chip starts only once every section and observer is
    # connected, which can take minutes.
    await graph.until(lambda: graph.monitor.latest_sample >= 0, timeout_s,
                      'waiting for the chip to publish', goal)
    await graph.ensure_dark()
    if graph.screen:
        # The screen's loops start active on a fresh graph and would chase their
        # receivers while the mesh locks, their heat moving the last column.
        await graph.hold_at({s: 0.0 for s in graph.screen})
    start = graph.monitor.latest_sample
    columns = planner.column_plans(phases)
    locked, passes = await lock_mesh(graph, plan, columns, timeout_s, goal, on_slice,
                                     ColumnAcquisition())
    on_slice()
    samples_to_lock = max(0, locked - start)
    mesh = planner.estimate_unitary(plan, {s: graph.monitor.pr_mean(s)
                                           for s in graph.mesh_sections})
    calibration = await calibrate_receivers(graph, phases, plan, columns, planner.planned_on,
                                            goal)
    screen = None
    if graph.screen:
        screen = await lock_screen(graph, unitary, plan, columns, calibration.offsets,
                                   goal=goal)
    programmed = Programmed(unitary, phases, plan, calibration.offsets, -1, screen,
                            calibration.sample, columns)
    probed, measured, kept, note = None, (), 0, ''
    if graph.structure.input_stage == 'modulators':
        probed = await verify_mesh(graph, unitary, int(graph.param('verify_probes')),
                                   int(graph.param('verify_samples')), goal)
        if graph.structure.receiver_ids and graph.param('fitted_receivers'):
            graph.receiver_fit = probed.receivers
            programmed.receiver_offsets = calibration.read_again(graph)
            probed = probed.read_through_fit()
        probed, measured, kept, note = await refine(graph, planner, programmed, probed, goal)
        mesh = probed.verification.measured
        if programmed.screen is not None:
            # The screen takes out each receiver's mean error on the probes.
            offsets = programmed.receiver_offsets
            programmed.screen = await lock_screen(
                graph, unitary, programmed.plan, programmed.columns, offsets,
                programmed.screen, probed.bias(unitary, offsets), goal)
        else:
            await lock_mesh(graph, programmed.plan, programmed.columns, timeout_s, goal)
    mesh = output_phased(mesh, programmed)
    programmed.locked_sample = graph.monitor.latest_sample
    estimate = fidelity(unitary, mesh), fidelity_free_output_phases(unitary, mesh)
    verified = None if probed is None else probed.verification
    return ProgramOutcome(programmed, samples_to_lock, *estimate, verified, passes,
                          measured, kept, note)


async def refine(graph: GraphClient, planner: Planner, programmed: Programmed,
                 probed: Probed, goal: object = None
                 ) -> tuple[Probed, tuple[float, ...], int, str]:
    """Move the targets for the mismatch measured, ``refine_passes`` times at most.

    Each pass fits the phases the mesh really has to the matrix the last
    verify step measured and moves every section's target so the loops take
    the mesh from there to the planned phases (``Planner.offset``), re-locks
    (the screen in rounds, as ever) and verifies on new probes. A pass that
    does not raise the fidelity measured (output phases free), or does not
    lock, is undone and ends the refinement, so noise cannot make the mesh
    worse nor a refinement fail the program. No pass runs once the fidelity
    measured reaches ``refine_below``. Returns the measurement kept, every
    fidelity measured, the passes kept and a note on a pass undone unmeasured
    or not needed ('' if none); ``programmed`` holds the plan kept.
    """
    probes, samples = int(graph.param('verify_probes')), int(graph.param('verify_samples'))
    enough = float(graph.param('refine_below'))
    measured, kept, note = [probed.verification.fidelity], 0, ''
    for draw in range(1, int(graph.param('refine_passes')) + 1):
        if enough < 1.0 and max(measured) >= enough:
            note = (f'refinement pass {draw} not needed: fidelity measured '
                    f'{max(measured):.6f} >= refine_below {enough:g}')
            break
        before = programmed.plan, programmed.columns
        programmed.plan, programmed.columns = planner.offset(
            programmed.plan, programmed.columns, programmed.phases,
            probed.verification.measured)
        candidate: Probed | None = None
        try:
            programmed.screen = await relock(graph, programmed.plan, programmed.columns,
                                             programmed.screen, programmed.receiver_offsets,
                                             goal)
            candidate = await verify_mesh(graph, programmed.unitary, probes, samples, goal,
                                          draw)
            measured.append(candidate.verification.fidelity)
        except OrchestratorError as error:
            # The program stands: back to the targets that locked.
            note = f'refinement pass {draw} undone: {error}'
            graph.logger.warning(note)
        if candidate is None or measured[-1] <= max(measured[:-1]):
            programmed.plan, programmed.columns = before
            programmed.screen = await relock(graph, programmed.plan, programmed.columns,
                                             programmed.screen, programmed.receiver_offsets,
                                             goal)
            break
        probed, kept = candidate, draw
    return probed, tuple(measured), kept, note


def fill_program_result(result: ProgramMesh.Result, outcome: ProgramOutcome,
                        sample_period_s: float, receiver_ids: tuple[str, ...],
                        n_sections: int) -> None:
    """Fill a successful program result and its message."""
    verified, programmed = outcome.verified, outcome.programmed
    screen = programmed.screen
    result.success = True
    result.samples_to_lock = outcome.samples_to_lock
    result.time_to_lock_s = outcome.samples_to_lock * sample_period_s
    result.estimated_fidelity = outcome.estimated_fidelity
    result.estimated_fidelity_free_output_phases = outcome.estimated_fidelity_free_output_phases
    if verified is not None:
        result.verify_probes = verified.n_probes
        result.amplitude_rmse = float(np.sqrt(np.mean(verified.amplitude_errors ** 2)))
        result.phase_rmse_rad = float(np.sqrt(np.mean(verified.phase_errors ** 2)))
    result.receiver_ids = list(receiver_ids)
    result.receiver_offsets_rad = [float(v) for v in programmed.receiver_offsets]
    result.calibration_sample = programmed.calibration_sample
    screen_text = ''
    if screen is not None:
        screen_text = f', then the output screen ({len(screen.targets)} loops'
        if np.any(screen.bias):
            screen_text += (f', moved by up to {1e3 * np.max(np.abs(screen.bias)):.0f} mrad '
                            "for the receivers' mean error on the probes")
        screen_text += ')'
    how = (f'measured with {verified.n_probes} probes' if verified is not None
           else 'estimated from the sections')
    tried = len(outcome.measured_fidelities) - 1
    if tried > 0:
        steps = ' -> '.join(f'{f:.6f}' for f in outcome.measured_fidelities)
        screen_text += (f'; refinement passes kept {outcome.refinements_kept} of {tried} '
                        f'(fidelity measured {steps}, output phases free)')
    if outcome.refinement_note:
        screen_text += f'; {outcome.refinement_note}'
    columns = (f' column by column ({outcome.acquisition_passes} passes)'
               if outcome.acquisition_passes else '')
    result.message = (f'locked {n_sections} sections{columns} in '
                      f'{outcome.samples_to_lock} samples{screen_text}; fidelity {how} '
                      f'{outcome.estimated_fidelity:.6f} '
                      f'({outcome.estimated_fidelity_free_output_phases:.6f} with output '
                      'phases free)')


def fill_plan(result: ProgramMesh.Result, plan: ProgrammingPlan,
              programmed: Programmed | None) -> None:
    """Fill the plan's part of a program result (every outcome reports it).

    After a successful program, the plan in force (a refinement re-plans).
    """
    if programmed is not None:
        plan = programmed.plan
    result.calibration_real = [float(v) for v in np.real(plan.calibration_vector)]
    result.calibration_imag = [float(v) for v in np.imag(plan.calibration_vector)]
    result.min_observability = plan.min_observability
    targets = {t.section_id: (t.target_pr, t.slope) for t in plan.targets}
    if programmed is not None and programmed.screen is not None:
        targets.update(programmed.screen.targets)
    result.section_ids = list(targets)
    result.target_prs = [pr for pr, _ in targets.values()]
    result.slopes = [slope for _, slope in targets.values()]
