"""The verify step over the graph: probe inputs, the realised matrix, the service's answer.

Mesh chips only: the loops hold, random probe vectors go in, and the output
detectors and the receivers give the matrix back (photonic_mesh.verify).
No rclpy: the procedures drive a ``GraphClient``.
"""

from __future__ import annotations

from typing import Any, TYPE_CHECKING

import numpy as np
from photonic_interfaces.srv import Verify
from photonic_mesh.metrics import fidelity
from photonic_mesh.mvm import with_output_phases
from photonic_mesh.verify import compare, probe_vectors, reconstruct, Verification

from .calibration import receiver_phases
from .errors import OrchestratorError
from .planning import Programmed

if TYPE_CHECKING:
    from .graph import GraphClient


async def verify_mesh(graph: GraphClient, unitary: np.ndarray, probes: int, average: int,
                      goal: Any = None) -> tuple[Verification, int, int]:
    """Measure the realised matrix with probe inputs (loops held); first and last sample.

    Leaves the loops held and the last probe applied: the caller re-locks.
    """
    if graph.structure.input_stage != 'modulators':
        raise OrchestratorError('verify needs a chip with input modulators (a mesh chip); '
                                'the paper chip makes its input with the psi loop')
    rng = np.random.default_rng(int(graph.param('seed')))
    vectors = probe_vectors(graph.structure.layout.n_modes, rng, probes or None)
    await graph.set_active(graph.mesh_sections + graph.screen, False)
    dark_outputs, dark_receivers = graph.monitor.dark()
    applied, outputs, receivers = [], [], []
    first = last = -1
    for vector in vectors.T:
        inputs, changed = await graph.set_input_vector(vector)
        # Only the input changed: one sample past it is already settled.
        reading = await graph.samples(average, goal=goal, after=changed)
        first = reading.first_sample if first < 0 else first
        last = reading.last_sample
        applied.append(inputs)
        outputs.append(reading.outputs_a - dark_outputs)
        receivers.append(reading.receivers_a - dark_receivers)
    # Readings are (4, n_receivers) per probe; reconstruct wants (n_rx, 4, K).
    measured = reconstruct(np.array(applied).T, np.array(outputs).T,
                           np.array(receivers).transpose(2, 1, 0))
    return compare(unitary, measured, len(applied)), first, last


async def verify_programmed(graph: GraphClient, programmed: Programmed, probes: int,
                            average_samples: int
                            ) -> tuple[Verification, np.ndarray, int, int]:
    """Do the verify service's work: measure, read the output phases, re-lock.

    ``probes`` 0 takes max(3 N, 24), ``average_samples`` 0 ``verify_samples``.
    Returns the verification, the measured matrix with its output phases,
    and the first and last sample of the probes.
    """
    n = graph.structure.layout.n_modes
    if probes and probes < n + 1:
        raise ValueError(f'probes must be 0 (max(3 N, 24)) or at least {n + 1} for '
                         f'{n} modes, got {probes}')
    average = int(average_samples) or int(graph.param('verify_samples'))
    verified, first, last = await verify_mesh(graph, programmed.unitary, int(probes), average)
    await graph.set_input_vector(programmed.plan.calibration_vector)
    chi, _ = await receiver_phases(graph, average)
    with_phases = with_output_phases(verified.measured, programmed.plan.calibration_vector,
                                     chi - programmed.receiver_offsets)
    await graph.lock(programmed.plan, float(graph.param('lock_timeout_s')),
                     screen=programmed.screen_targets)
    programmed.locked_sample = graph.monitor.latest_sample
    return verified, with_phases, first, last


def fill_verify_response(response: Verify.Response, unitary: np.ndarray,
                         verified: Verification, with_phases: np.ndarray, first: int,
                         last: int) -> None:
    """Fill a successful verify response and its message."""
    response.success = True
    response.probes = verified.n_probes
    response.fidelity = fidelity(unitary, with_phases)
    response.fidelity_free_output_phases = verified.fidelity
    response.measured_real = [float(v) for v in verified.aligned.real.ravel()]
    response.measured_imag = [float(v) for v in verified.aligned.imag.ravel()]
    response.amplitude_errors = [float(v) for v in verified.amplitude_errors.ravel()]
    response.phase_errors = [float(v) for v in verified.phase_errors.ravel()]
    response.first_sample, response.last_sample = int(first), int(last)
    response.message = (f'measured with {verified.n_probes} probes: fidelity '
                        f'{response.fidelity:.6f} ({verified.fidelity:.6f} with output phases '
                        f'free), amplitude rms error '
                        f'{np.sqrt(np.mean(verified.amplitude_errors ** 2)):.2e}, phase rms '
                        f'{np.sqrt(np.mean(verified.phase_errors ** 2)):.2e} rad')
