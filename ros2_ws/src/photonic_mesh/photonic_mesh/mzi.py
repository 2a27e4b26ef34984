r"""The paper's Mach-Zehnder interferometer as a programmable 2x2 gate.

Convention (DESIGN.md, paper Eq. 1): heater ``phi`` on the lower input arm,
a coupler, heater ``theta`` on the upper internal arm, a second coupler::

    T = K2 diag(e^{-j theta}, 1) K1 diag(1, e^{-j phi})

with the ideal coupler ``K = 1/sqrt(2) [[1, -j], [-j, 1]]``. Every heater
delays its arm, so a phase ``p`` multiplies the field by ``e^{-j p}``.
Positions: A1/A2 inputs, B1/B2 internal arms, C1/C2 outputs. All functions
broadcast over arrays, so one call handles a whole column of a mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

ComplexArray = NDArray[np.complex128]
FloatArray = NDArray[np.float64]


def coupler_matrix(splitting_error: float = 0.0) -> ComplexArray:
    r"""Directional coupler ``[[c, -j s], [-j s, c]]`` with ``c = cos(pi/4 + e)``.

    ``splitting_error`` e = 0 gives the ideal 50/50 coupler of DESIGN.md.
    """
    angle = np.pi / 4 + splitting_error
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -1j * s], [-1j * s, c]], dtype=complex)


def mzi_transfer(theta: float, phi: float, splitting_errors: tuple[float, float] = (0.0, 0.0)
                 ) -> ComplexArray:
    r"""Transfer matrix of one MZI (paper Eq. 1 for ideal couplers).

    .. math:: T = -j e^{-j\theta/2} \begin{bmatrix} \sin(\theta/2) & \cos(\theta/2) e^{-j\phi}
              \\ \cos(\theta/2) & -\sin(\theta/2) e^{-j\phi} \end{bmatrix}
    """
    k1 = coupler_matrix(splitting_errors[0])
    k2 = coupler_matrix(splitting_errors[1])
    return (k2 @ np.diag([np.exp(-1j * theta), 1.0]) @ k1
            @ np.diag([1.0, np.exp(-1j * phi)]))


@dataclass(frozen=True)
class MziFields:
    """Complex fields at the positions A, B, C of one or many MZIs."""

    a1: ComplexArray
    a2: ComplexArray
    b1: ComplexArray
    b2: ComplexArray
    c1: ComplexArray
    c2: ComplexArray

    @property
    def total_power(self) -> FloatArray:
        """``P_T = P(C1) + P(C2)``, the paper's normalising power (Eq. 2)."""
        return np.abs(self.c1) ** 2 + np.abs(self.c2) ** 2


def _coupler_apply(x1: ArrayLike, x2: ArrayLike, splitting_error: ArrayLike
                   ) -> tuple[ComplexArray, ComplexArray]:
    angle = np.pi / 4 + np.asarray(splitting_error, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    x1 = np.asarray(x1, dtype=complex)
    x2 = np.asarray(x2, dtype=complex)
    return c * x1 - 1j * s * x2, -1j * s * x1 + c * x2


def mzi_fields(a1: ArrayLike, a2: ArrayLike, theta: ArrayLike, phi: ArrayLike,
               splitting_error_1: ArrayLike = 0.0, splitting_error_2: ArrayLike = 0.0
               ) -> MziFields:
    """Propagate input fields ``(a1, a2)`` through MZIs; arrays broadcast."""
    a1 = np.asarray(a1, dtype=complex)
    a2 = np.asarray(a2, dtype=complex)
    b1, b2 = _coupler_apply(a1, a2 * np.exp(-1j * np.asarray(phi)), splitting_error_1)
    c1, c2 = _coupler_apply(b1 * np.exp(-1j * np.asarray(theta)), b2, splitting_error_2)
    return MziFields(a1, a2, b1, b2, c1, c2)


@dataclass(frozen=True)
class SectionResponse:
    """Power ratios of both sections of MZIs and their phase derivatives.

    ``pr_b = P(B2)/P_T`` (section phi, paper Eq. 3), ``pr_c = P(C1)/P_T``
    (section theta). ``dpr_b_dphi`` and ``dpr_c_dtheta`` are exact
    derivatives; their sign is the slope a loop locks on and their magnitude
    is the section's observability (DESIGN.md).
    """

    fields: MziFields
    pr_b: FloatArray
    pr_c: FloatArray
    dpr_b_dphi: FloatArray
    dpr_c_dtheta: FloatArray

    @property
    def total_power(self) -> FloatArray:
        """``P_T`` of every MZI."""
        return self.fields.total_power


def section_response(a1: ArrayLike, a2: ArrayLike, theta: ArrayLike, phi: ArrayLike,
                     splitting_error_1: ArrayLike = 0.0, splitting_error_2: ArrayLike = 0.0,
                     dark_threshold: float = 1e-300) -> SectionResponse:
    r"""Power ratios and their exact derivatives for MZIs fed with ``(a1, a2)``.

    ``B2 = -j s_1 a1 + c_1 a2 e^{-j phi}``, so ``dB2/dphi = -j c_1 a2 e^{-j phi}``
    and ``dP(B2)/dphi = 2 Re(conj(B2) dB2/dphi)``; with ideal couplers this is
    the derivative of Eq. 3, ``E1 E2 cos(chi + phi)/P_T``. Likewise
    ``dC1/dtheta = -j c_2 B1 e^{-j theta}``. Where no light reaches an MZI
    (``P_T`` below ``dark_threshold``) the ratios are 1/2 and the derivatives
    0: such a section is unobservable.
    """
    fields = mzi_fields(a1, a2, theta, phi, splitting_error_1, splitting_error_2)
    total = fields.total_power
    lit = total > dark_threshold
    safe_total = np.where(lit, total, 1.0)
    cos_1 = np.cos(np.pi / 4 + np.asarray(splitting_error_1, dtype=float))
    cos_2 = np.cos(np.pi / 4 + np.asarray(splitting_error_2, dtype=float))
    db2 = -1j * cos_1 * fields.a2 * np.exp(-1j * np.asarray(phi))
    dc1 = -1j * cos_2 * fields.b1 * np.exp(-1j * np.asarray(theta))
    dpr_b = 2.0 * np.real(np.conj(fields.b2) * db2) / safe_total
    dpr_c = 2.0 * np.real(np.conj(fields.c1) * dc1) / safe_total
    return SectionResponse(
        fields=fields,
        pr_b=np.where(lit, np.abs(fields.b2) ** 2 / safe_total, 0.5),
        pr_c=np.where(lit, np.abs(fields.c1) ** 2 / safe_total, 0.5),
        dpr_b_dphi=np.where(lit, dpr_b, 0.0),
        dpr_c_dtheta=np.where(lit, dpr_c, 0.0),
    )


def phase_detector_chi(p_c1: ArrayLike, p_c2: ArrayLike, p_b2: ArrayLike) -> FloatArray:
    r"""Input phase difference from an MZI used as a phase detector (Eqs. 7-8).

    With ``theta = pi/2`` the paper's Eq. 8,
    ``atan((P(C1) + P(C2) - 2 P(B2)) / (P(C1) - P(C2)))``, evaluated with
    ``atan2`` over all four quadrants, returns ``-(chi_A + phi)`` in this
    project's convention (DESIGN.md), wrapped to ``(-pi, pi]``.
    """
    p_c1 = np.asarray(p_c1, dtype=float)
    p_c2 = np.asarray(p_c2, dtype=float)
    p_b2 = np.asarray(p_b2, dtype=float)
    return np.arctan2(p_c1 + p_c2 - 2.0 * p_b2, p_c1 - p_c2)


def receiver_chi(g_plus: ArrayLike, g_minus: ArrayLike, h_plus: ArrayLike,
                 h_minus: ArrayLike) -> FloatArray:
    r"""Phase difference measured by a coherent receiver (paper Eq. 4, with atan2)."""
    return np.arctan2(np.asarray(g_plus) - np.asarray(g_minus),
                      np.asarray(h_plus) - np.asarray(h_minus))
