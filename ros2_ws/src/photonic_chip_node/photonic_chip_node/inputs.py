"""The modulators' input vector of an N x N chip: its parameters and the service request.

Pure. The paper chip makes its input with the psi generator instead: it
ignores the parameters and refuses the request.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from photonic_mesh.chip import Chip

from .parameters import Declaration, parameter_descriptor


def input_vector_declarations(n_modes: int) -> list[Declaration]:
    """Return ``input_vector_real`` and ``input_vector_imag`` of an ``n_modes`` chip."""
    # The modulators' first setting: the calibration vector of a programmed
    # mesh (photonic up's program block) without a service call race.
    return [(f'input_vector_{part}', default, parameter_descriptor(
        f'input_vector_{part}',
        f'{part} part of the input vector the modulators start with '
        f'({n_modes} values; N x N chips only, normalised to the chip power)',
        True, None, None))
        for part, default in (('real', [1.0] + [0.0] * (n_modes - 1)), ('imag', [0.0] * n_modes))]


def input_vector(real: Sequence[float], imag: Sequence[float], n_modes: int) -> np.ndarray:
    """Return the complex input vector of the two parameters (ValueError: lengths differ)."""
    real, imag = list(real), list(imag)
    if len(real) != len(imag):
        raise ValueError(f'input_vector_real has {len(real)} values, '
                         f'input_vector_imag {len(imag)}: give {n_modes} of each')
    return np.array(real) + 1j * np.array(imag)


def set_requested_vector(chip: Chip, real: Sequence[float],
                         imag: Sequence[float]) -> tuple[np.ndarray | None, str]:
    """Apply a ``set_input_vector`` request; return the vector applied, or None and why not."""
    if chip.input_stage != 'modulators':
        return None, ('the paper chip makes its input with the psi generator '
                      '(heater gen_r0_psi); set_input_vector works on mesh chips only')
    n_modes = chip.n_modes
    if len(real) != n_modes or len(imag) != n_modes:
        return None, (f'this chip has {n_modes} inputs: expected {n_modes} real and '
                      f'{n_modes} imaginary parts, got {len(real)} and {len(imag)}')
    vector = np.asarray(real, dtype=float) + 1j * np.asarray(imag, dtype=float)
    try:
        return chip.set_input_vector(vector), ''
    except ValueError as error:
        return None, str(error)
