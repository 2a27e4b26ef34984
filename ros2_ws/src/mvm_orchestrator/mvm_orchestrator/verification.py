"""The verify step over the graph: probe inputs, the realised matrix, the service's answer.

Mesh chips only: the loops hold, random probe vectors go in, and the output
detectors and the receivers give the matrix back (photonic_mesh.verify).
No rclpy: the procedures drive a ``GraphClient``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, TYPE_CHECKING

import numpy as np
from photonic_interfaces.srv import Verify
from photonic_mesh.metrics import fidelity
from photonic_mesh.mvm import phase_bias, with_output_phases
from photonic_mesh.verify import (compare, probe_vectors, ReceiverFit,
                                  reconstruct_with_receivers, Verification)

from .calibration import relock
from .errors import OrchestratorError
from .planning import Programmed

if TYPE_CHECKING:
    from .graph import GraphClient


@dataclass(frozen=True)
class Probed:
    """A verify measurement: the realised matrix and what each probe gave."""

    verification: Verification
    applied: np.ndarray      # (K, N) the probes as applied
    chi: np.ndarray          # (K, N - 1) raw receiver phases as read (offsets kept)
    first: int
    last: int
    receivers: ReceiverFit   # the receivers' constants fitted on the probes
    outputs: np.ndarray      # (K, N) output detector currents, dark subtracted
    receiver_currents: np.ndarray  # (K, N - 1, 4) gp, gm, hp, hm, dark subtracted

    def read_through_fit(self) -> 'Probed':
        """Return the same probes with their phases read through the fitted receivers."""
        chi = self.receivers.phases(self.outputs.T, self.receiver_currents.transpose(1, 2, 0))
        return replace(self, chi=chi.T)

    def bias(self, unitary: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """Each receiver's mean phase error of the measured matrix (``phase_bias``)."""
        return phase_bias(unitary, self.verification.measured, self.applied,
                          self.chi - offsets)


async def verify_mesh(graph: GraphClient, unitary: np.ndarray, probes: int, average: int,
                      goal: Any = None, draw: int = 0) -> Probed:
    """Measure the realised matrix with probe inputs (loops held).

    ``draw`` picks another set of probes for the same seed (0: the seed's
    own). Leaves the loops held and the last probe applied: the caller
    re-locks.
    """
    if graph.structure.input_stage != 'modulators':
        raise OrchestratorError('verify needs a chip with input modulators (a mesh chip); '
                                'the paper chip makes its input with the psi loop')
    seed = int(graph.param('seed'))
    rng = np.random.default_rng([seed, draw] if draw else seed)
    vectors = probe_vectors(graph.structure.layout.n_modes, rng, probes or None)
    await graph.set_active(graph.mesh_sections + graph.screen, False)
    dark_outputs, dark_receivers = graph.monitor.dark()
    applied, outputs, receivers, chi = [], [], [], []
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
        chi.append(graph.measure(reading)[1])
    # Readings are (4, n_receivers) per probe; reconstruct wants (n_rx, 4, K).
    currents = np.array(receivers).transpose(0, 2, 1)
    measured, fit = reconstruct_with_receivers(np.array(applied).T, np.array(outputs).T,
                                               currents.transpose(1, 2, 0))
    return Probed(compare(unitary, measured, len(applied)), np.array(applied), np.array(chi),
                  first, last, fit, np.array(outputs), currents)


async def verify_programmed(graph: GraphClient, programmed: Programmed, probes: int,
                            average_samples: int) -> tuple[Probed, np.ndarray]:
    """Do the verify service's work: measure, read the output phases, re-lock.

    ``probes`` 0 takes max(3 N, 24), ``average_samples`` 0 ``verify_samples``.
    Returns the measurement and the measured matrix with its output phases.
    """
    n = graph.structure.layout.n_modes
    if probes and probes < n + 1:
        raise ValueError(f'probes must be 0 (max(3 N, 24)) or at least {n + 1} for '
                         f'{n} modes, got {probes}')
    average = int(average_samples) or int(graph.param('verify_samples'))
    probed = await verify_mesh(graph, programmed.unitary, int(probes), average)
    programmed.screen = await relock(graph, programmed.plan, programmed.columns,
                                     programmed.screen, programmed.receiver_offsets)
    programmed.locked_sample = graph.monitor.latest_sample
    return probed, output_phased(probed.verification.measured, programmed)


def output_phased(measured: np.ndarray, programmed: Programmed) -> np.ndarray:
    """``measured`` with the output phases the receivers read on the screen's input.

    Without a screen (the paper chip) the matrix as measured.
    """
    screen = programmed.screen
    if screen is None or screen.chi is None:
        return measured
    return with_output_phases(measured, screen.vector, screen.chi)


def fill_verify_response(response: Verify.Response, unitary: np.ndarray, probed: Probed,
                         with_phases: np.ndarray) -> None:
    """Fill a successful verify response and its message."""
    verified = probed.verification
    response.success = True
    response.probes = verified.n_probes
    response.fidelity = fidelity(unitary, with_phases)
    response.fidelity_free_output_phases = verified.fidelity
    response.measured_real = [float(v) for v in verified.aligned.real.ravel()]
    response.measured_imag = [float(v) for v in verified.aligned.imag.ravel()]
    response.amplitude_errors = [float(v) for v in verified.amplitude_errors.ravel()]
    response.phase_errors = [float(v) for v in verified.phase_errors.ravel()]
    response.first_sample, response.last_sample = int(probed.first), int(probed.last)
    response.message = (f'measured with {verified.n_probes} probes: fidelity '
                        f'{response.fidelity:.6f} ({verified.fidelity:.6f} with output phases '
                        f'free), amplitude rms error '
                        f'{np.sqrt(np.mean(verified.amplitude_errors ** 2)):.2e}, phase rms '
                        f'{np.sqrt(np.mean(verified.phase_errors ** 2)):.2e} rad')
