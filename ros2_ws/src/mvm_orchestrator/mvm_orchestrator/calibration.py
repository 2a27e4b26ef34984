"""Receiver calibration and the output screen's lock, run over the graph.

DESIGN.md, Supplement 1: on the paper chip the psi loop makes ``[1, 0]``
(PR(A) = 1, the extremum) and the theta loop locks PR(C) = 1/2, where
``chi_C`` can only be 0; the offset is the circular mean of the readings.
On a mesh chip the receivers sit behind the output phase screen: with the
screen heaters off (``set_power`` 0) and the mesh locked, then held on a
flat output of the planned mesh (no receiver next to a faint output, whose
phase carries the model's error most), ``chi`` before the screen is known
from the locked sections' model, and the offset (hybrid phase plus the
screen's phase at zero drive, which the chip cannot tell apart: its output
reference, see photonic_mesh.mvm) is the circular mean of measured minus
known. Then the screen's loops lock on a flat input (every
output equally bright, every receiver at its steepest point) while the mesh
holds, and the mesh relocks while the screen holds, in rounds. After the
verify step a refinement moves the screen by each receiver's mean phase
error of the measured matrix (``photonic_mesh.mvm.phase_bias``): one
input's errors, faint outputs above all, no longer set every product's
reference.

No rclpy: the procedures drive a ``GraphClient``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TYPE_CHECKING

import numpy as np
from photonic_mesh.correction import model_unitary, PassiveModel
from photonic_mesh.mesh import MeshPhases
from photonic_mesh.metrics import wrap_phase
from photonic_mesh.mvm import (flat_input, known_receiver_chi, receiver_amplitudes,
                               receiver_offsets, relative_phases, screen_setpoints)
from photonic_mesh.programming import ProgrammingPlan

from .acquisition import lock_mesh
from .planning import PSI, ScreenSetting

if TYPE_CHECKING:
    from .analysis import Reading
    from .graph import GraphClient

# Correction passes of one screen lock, rounds of screen and mesh, and how close
# the receivers must read the screen's phases (rad) for either to end: a tenth
# of a 7-bit phase error (49 mrad); each relock of the mesh moves them by a few.
SCREEN_PASSES = 4
SCREEN_ROUNDS = 4
SCREEN_TOLERANCE_RAD = 5e-3
# No relock of the mesh after a screen heater moved this little: its heat moves
# the last column by 4 mrad at the paper profile's 2 % crosstalk (20 at 10 %),
# less than two relocks land apart (the receivers read 15-20 mrad apart, N = 16).
SCREEN_HEAT_RAD = 0.2


@dataclass(frozen=True)
class ReceiverCalibration:
    """The receivers' offsets, and the reading and known phases they came from."""

    offsets: np.ndarray
    sample: int                  # the reading's last sample
    reading: Reading | None      # None without receivers
    known: np.ndarray

    def read_again(self, graph: GraphClient) -> np.ndarray:
        """Return the offsets of the same reading as ``graph.measure`` reads it now.

        After the verify step the receivers are read through their fitted
        constants, whose phase convention differs from Eq. 4's by a few mrad
        per receiver; the offsets must be in the convention of the readings.
        """
        if self.reading is None:
            return self.offsets
        return receiver_offsets(graph.measure(self.reading)[1][None, :], self.known)


async def calibrate_receivers(graph: GraphClient, phases: MeshPhases, plan: ProgrammingPlan,
                              columns: tuple[ProgrammingPlan, ...],
                              planned_on: PassiveModel | None, goal: Any = None
                              ) -> ReceiverCalibration:
    """Receiver offsets from a state of known ``chi`` (module docstring).

    ``columns`` are the column plans if the mesh is acquired by columns
    (``acquisition.lock_mesh``); ``planned_on`` is the measured model the
    plan was made for, if any.
    """
    if not graph.structure.receiver_ids:
        return ReceiverCalibration(np.zeros(0), graph.monitor.latest_sample, None, np.zeros(0))
    timeout = float(graph.param('lock_timeout_s'))
    paper = graph.structure.input_stage == 'generator'
    if paper:
        # Supplement 1: [1, 0] in, theta at PR(C) = 1/2 (theta = pi/2), chi_C = 0.
        theta = 'mzi_c0_r0_theta'
        # Where psi makes the calibration vector: the climb to PR(A) = 1 may end a
        # period away, and psi's crosstalk onto the gate grows with its power.
        psi_power = float(graph.monitor.states[PSI].heater_power_w)
        await graph.set_active(('mzi_c0_r0_phi',), False)
        await graph.set_targets({PSI: (1.0, 1), theta: (0.5, 1)})
        await graph.wait_settled((PSI, theta), timeout, 'Supplement 1 state', goal)
        known_phases = MeshPhases(phases.layout, np.array([np.pi / 2]),
                                  phases.phi.copy(), np.zeros(2))
        known = known_receiver_chi(known_phases, [1.0, 0.0])
    else:
        # The screen off (the output reference) moves the mesh by crosstalk: it relocks.
        await graph.hold_at({s: 0.0 for s in graph.screen})
        await lock_mesh(graph, plan, columns, timeout, goal)
        # Read on a flat output of the mesh held: the calibration vector's faint
        # outputs would carry the model's error in their phases.
        model = planned_on or PassiveModel.ideal(phases.layout)
        flat = flat_input(model_unitary(model, phases.theta, phases.phi),
                          np.zeros(phases.layout.n_modes - 1))
        await graph.set_active(graph.mesh_sections, False)
        vector, _ = await graph.set_input_vector(flat)
        known = known_receiver_chi(phases, vector, planned_on)
    chi, reading = await receiver_phases(graph, int(graph.param('calibration_samples')), goal)
    if paper:
        await graph.hold_at({PSI: psi_power})
        await graph.lock(plan, timeout, goal)
    else:
        await _back_on_calibration(graph, plan, columns, timeout, goal)
    return ReceiverCalibration(receiver_offsets(chi[None, :], known), reading.last_sample,
                               reading, known)


async def receiver_phases(graph: GraphClient, samples: int, goal: Any = None
                          ) -> tuple[np.ndarray, Reading]:
    """Mean receiver phases (offsets kept) after settling, and their reading."""
    await graph.samples(int(graph.param('settle_samples')), goal=goal)
    reading = await graph.samples(samples, goal=goal)
    return graph.measure(reading)[1], reading


async def lock_screen(graph: GraphClient, unitary: np.ndarray, plan: ProgrammingPlan,
                      columns: tuple[ProgrammingPlan, ...], offsets: np.ndarray,
                      previous: ScreenSetting | None = None,
                      correction: np.ndarray | None = None, goal: Any = None) -> ScreenSetting:
    """Lock the screen so the receivers read ``chi(U x)`` on a flat input ``x``.

    ``x = U^-1 f`` with ``f`` of equal amplitudes, phased so every receiver's
    raw phase is 0 there: each ratio sits at its steepest point and no
    output is faint, so the lock is precise whatever the calibration
    vector's outputs are. A refinement keeps ``previous``'s input and moves
    its phases by ``correction`` (``Probed.bias``): on the same input the
    move is exactly that, from what the receivers read there now (the
    probes saw the screen as it is, and a change of the receivers' reading,
    ``fitted_receivers``, moves what the old goal means). The mesh holds
    meanwhile (its targets are for the calibration vector); the rounds of
    ``relock`` then take out what the screen's heat does to the mesh.
    """
    await graph.set_active(graph.mesh_sections, False)
    if previous is None:
        bias = np.zeros(len(graph.screen))
        applied, _ = await graph.set_input_vector(flat_input(unitary, -offsets))
        wanted = relative_phases(unitary @ applied)
    else:
        bias = previous.bias + correction
        applied, _ = await graph.set_input_vector(previous.vector)
        chi, _ = await receiver_phases(graph, int(graph.param('average_samples')), goal)
        wanted = chi - offsets - correction
    screen = ScreenSetting(applied, wanted, bias,
                           receiver_amplitudes(np.abs(unitary @ applied) ** 2))
    await _lock_screen_here(graph, screen, offsets, goal)
    return await relock(graph, plan, columns, screen, offsets, goal)


async def _lock_screen_here(graph: GraphClient, screen: ScreenSetting, offsets: np.ndarray,
                            goal: Any) -> np.ndarray:
    """Lock the screen's loops on the input applied; passes correct the ratio's bend.

    The loops lock the receivers' ``g+ / (g+ + g-)``, which receiver
    imbalance bends against Eq. 4's atan2: each pass moves the wanted phase
    by the residual Eq. 4 reports, until it is within ``SCREEN_TOLERANCE_RAD``.
    Returns the last pass's residual (wanted minus read).
    """
    timeout = float(graph.param('lock_timeout_s'))
    average = int(graph.param('average_samples'))
    wanted = screen.goal_chi + offsets
    for _ in range(SCREEN_PASSES):
        screen.targets = dict(zip(graph.screen, screen_setpoints(wanted, screen.amplitudes)))
        await graph.set_targets(screen.targets)
        await graph.set_active(graph.screen, True)
        await graph.wait_settled(graph.screen, timeout, 'locking the output screen', goal)
        residual = await _read_screen(graph, screen, offsets, average, goal)
        if np.max(np.abs(residual)) <= SCREEN_TOLERANCE_RAD:
            break
        wanted = wanted + residual
    await graph.set_active(graph.screen, False)
    return residual


async def _read_screen(graph: GraphClient, screen: ScreenSetting, offsets: np.ndarray,
                       average: int, goal: Any) -> np.ndarray:
    """Read the receivers on the input applied into ``screen.chi``; return wanted minus read."""
    chi, _ = await receiver_phases(graph, average, goal)
    screen.chi = chi - offsets
    return wrap_phase(screen.goal_chi - screen.chi)


async def relock(graph: GraphClient, plan: ProgrammingPlan,
                 columns: tuple[ProgrammingPlan, ...], screen: ScreenSetting | None,
                 offsets: np.ndarray, goal: Any = None) -> ScreenSetting | None:
    """Lock the mesh (``acquisition.lock_mesh``), then the screen on its own input, in rounds.

    Each holds while the other locks. The rounds end when the receivers read
    the screen's phases within ``SCREEN_TOLERANCE_RAD`` after the mesh
    locked, or on a screen lock that moved no heater by more than
    ``SCREEN_HEAT_RAD`` (at N = 16 the receivers read 15-20 mrad off after
    every relock, and four rounds never ended within tolerance).
    Leaves the mesh on the calibration vector (locked, or held after the
    columns) and the screen held.
    """
    timeout = float(graph.param('lock_timeout_s'))
    await lock_mesh(graph, plan, columns, timeout, goal)
    if screen is None:
        return None
    average = int(graph.param('average_samples'))
    for rounds in range(SCREEN_ROUNDS + 1):
        await graph.set_active(graph.mesh_sections, False)
        await graph.set_input_vector(screen.vector)
        residual = await _read_screen(graph, screen, offsets, average, goal)
        if np.max(np.abs(residual)) <= SCREEN_TOLERANCE_RAD or rounds == SCREEN_ROUNDS:
            break
        # Heater out_r<m+1>_delta moves output m + 1 against output 0: chi_0 .. chi_m.
        move = np.max(np.abs(np.cumsum(residual)))
        residual = await _lock_screen_here(graph, screen, offsets, goal)
        if move <= SCREEN_HEAT_RAD:
            rounds += 1
            break
        await lock_mesh(graph, plan, columns, timeout, goal)
    await _back_on_calibration(graph, plan, columns, timeout, goal)
    off = np.max(np.abs(residual))
    if off > SCREEN_TOLERANCE_RAD:
        graph.logger.warning(
            f'the output screen and the mesh did not settle together in {rounds} '
            f'round{"s" * (rounds != 1)}: the receivers read up to {1e3 * off:.1f} mrad off '
            "the screen's phases after the last")
    return screen


async def _back_on_calibration(graph: GraphClient, plan: ProgrammingPlan,
                               columns: tuple[ProgrammingPlan, ...], timeout_s: float,
                               goal: Any) -> None:
    """After a reading on another input with the mesh held: the calibration vector again.

    Acquired by columns the mesh stays held (nothing moved); otherwise its
    loops lock on the vector again.
    """
    if columns:
        await graph.set_input_vector(plan.calibration_vector)
    else:
        await graph.lock(plan, timeout_s, goal)
