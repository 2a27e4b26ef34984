"""Receiver calibration and the output screen's lock, run over the graph.

DESIGN.md, Supplement 1: on the paper chip the psi loop makes ``[1, 0]``
(PR(A) = 1, the extremum) and the theta loop locks PR(C) = 1/2, where
``chi_C`` can only be 0; the offset is the circular mean of the readings.
On a mesh chip the receivers sit behind the output phase screen: with the
screen heaters off (``set_power`` 0) and the mesh locked, ``chi`` before the
screen is known from the locked sections' model, and the offset (hybrid
phase plus the screen's phase at zero drive, which the chip cannot tell
apart: its output reference, see photonic_mesh.mvm) is the circular mean of
measured minus known. Then the screen's loops lock every receiver to
``chi(U x_cal)`` plus its offset, and one correction pass takes the residual
from the full Eq. 4 reading: the full U, output phases included, is set
against that reference.

No rclpy: the procedures drive a ``GraphClient``.
"""

from __future__ import annotations

from typing import Any, TYPE_CHECKING

import numpy as np
from photonic_mesh.correction import PassiveModel
from photonic_mesh.mesh import MeshPhases
from photonic_mesh.metrics import wrap_phase
from photonic_mesh.mvm import (known_receiver_chi, receiver_amplitudes, receiver_offsets,
                               relative_phases, screen_setpoints)
from photonic_mesh.programming import ProgrammingPlan

from .planning import PSI

if TYPE_CHECKING:
    from .graph import GraphClient


async def calibrate_receivers(graph: GraphClient, phases: MeshPhases, plan: ProgrammingPlan,
                              planned_on: PassiveModel | None, goal: Any = None
                              ) -> tuple[np.ndarray, int]:
    """Receiver offsets from a state of known ``chi`` (module docstring); last sample.

    ``planned_on`` is the measured model the plan was made for, if any.
    """
    if not graph.structure.receiver_ids:
        return np.zeros(0), graph.monitor.latest_sample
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
        # The screen off (the output reference) moves the mesh by crosstalk: it settles.
        off = await graph.hold_at({s: 0.0 for s in graph.screen})
        await graph.wait_settled(graph.pr_sections, timeout, 'mesh with the screen off',
                                 goal, after=off)
        known = known_receiver_chi(phases, plan.calibration_vector, planned_on)
    chi, sample = await receiver_phases(graph, int(graph.param('calibration_samples')), goal)
    if paper:
        await graph.hold_at({PSI: psi_power})
        await graph.lock(plan, timeout, goal)
    return receiver_offsets(chi[None, :], known), sample


async def receiver_phases(graph: GraphClient, samples: int, goal: Any = None
                          ) -> tuple[np.ndarray, int]:
    """Mean receiver phases (Eq. 4, offsets kept) after settling, and the last sample."""
    await graph.samples(int(graph.param('settle_samples')), goal=goal)
    reading = await graph.samples(samples, goal=goal)
    return graph.measure(reading)[1], reading.last_sample


async def lock_screen(graph: GraphClient, unitary: np.ndarray, plan: ProgrammingPlan,
                      offsets: np.ndarray, goal: Any = None
                      ) -> tuple[dict[str, tuple[float, int]], np.ndarray]:
    """Lock the screen so the receivers read ``chi(U x_cal)``; returns targets and chi.

    The loops lock the receivers' g+ / (g+ + g-) ratio, which receiver
    imbalance bends slightly against Eq. 4's atan2; one pass moves the
    wanted phase by the residual Eq. 4 reports.
    """
    timeout = float(graph.param('lock_timeout_s'))
    output = unitary @ plan.calibration_vector
    goal_chi = relative_phases(output)
    amplitudes = receiver_amplitudes(np.abs(output) ** 2)
    average = int(graph.param('average_samples'))
    wanted = goal_chi + offsets
    targets = dict(zip(graph.screen, screen_setpoints(wanted, amplitudes)))
    await graph.lock(plan, timeout, goal, screen=targets)
    chi, _ = await receiver_phases(graph, average, goal)
    # The correction pass: only the screen's targets change.
    wanted = wanted + wrap_phase(goal_chi + offsets - chi)
    targets = dict(zip(graph.screen, screen_setpoints(wanted, amplitudes)))
    await graph.set_targets(targets)
    await graph.wait_settled(graph.pr_sections + graph.screen, timeout,
                             'locking the output screen', goal)
    chi, _ = await receiver_phases(graph, average, goal)
    return targets, chi - offsets
