"""One matrix-vector product on the programmed mesh, and the multiply service's answer.

No rclpy: the product runs on a ``GraphClient``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from photonic_interfaces.srv import MatrixVectorProduct
from photonic_mesh.mvm import product_result, ProductResult

from .calibration import relock
from .planning import Programmed

if TYPE_CHECKING:
    from .graph import GraphClient
    from .analysis import Reading


async def multiply(graph: GraphClient, programmed: Programmed, vector: np.ndarray,
                   average: int) -> tuple[ProductResult, Reading]:
    """Run one product on the programmed mesh (loops held, relock when due)."""
    period = float(graph.param('relock_period_s'))
    elapsed = (graph.monitor.latest_sample - programmed.locked_sample) * \
        graph.monitor.sample_period_s
    if period > 0 and elapsed >= period:
        graph.logger.info(f're-locking the mesh and the screen after {elapsed:.3g} s of '
                          'chip time')
        programmed.screen = await relock(graph, programmed.plan, programmed.columns,
                                         programmed.screen, programmed.receiver_offsets)
        programmed.locked_sample = graph.monitor.latest_sample
    await graph.set_active(graph.mesh_sections + graph.screen, False)
    applied, first = await graph.set_input_vector(vector)
    # Modulators apply an input at once, as the verify step's probes read it;
    # the paper chip's psi loop locks to it first.
    settle = 1 if graph.structure.input_stage == 'modulators' else \
        max(1, int(graph.param('settle_samples')))
    reading = await graph.samples(average, after=first + settle - 1)
    ratios, chi = graph.measure(reading)
    result = product_result(programmed.unitary, applied, ratios,
                            chi - programmed.receiver_offsets)
    return result, reading


def fill_product_response(response: MatrixVectorProduct.Response, result: ProductResult,
                          reading: Reading) -> None:
    """Fill a successful multiply response from a product and its reading."""
    def split(values: np.ndarray) -> tuple[list[float], list[float]]:
        return [float(v) for v in np.real(values)], [float(v) for v in np.imag(values)]
    response.success = True
    response.applied_real, response.applied_imag = split(result.applied)
    response.expected_real, response.expected_imag = split(result.expected)
    response.measured_real, response.measured_imag = split(result.measured)
    response.measured_power_ratios = [float(v) for v in result.measured_ratios]
    response.expected_power_ratios = [float(v) for v in result.expected_ratios]
    response.measured_relative_phases = [float(v) for v in result.measured_chi]
    response.expected_relative_phases = [float(v) for v in result.expected_chi]
    response.power_errors = [float(v) for v in result.errors.power_errors]
    response.phase_errors = [float(v) for v in result.errors.phase_errors]
    response.first_sample = int(reading.first_sample)
    response.last_sample = int(reading.last_sample)
