r"""Error-aware programming: phases and targets for the mesh as it really is.

A mesh with coupler splitting errors and unequal arm losses does not
implement ``decompose(U)``'s phases as ``U``, and locking every section to
the PRs the ideal model predicts moves each phase further off (every
section sees the wrong inputs downstream). ``fit_phases`` finds the phases
that best realise ``U`` on a ``PassiveModel`` of the mesh (least squares,
from the ideal decomposition, with an analytic Jacobian), and
``plan_device_targets`` computes the PRs each section's detectors then read
on that model. The model comes from the chip's own detectors
(``characterisation``), never from the simulator's truth. After a verify
step, ``realised_phases`` fits the phases the mesh really has to the matrix
measured, and ``offset_targets`` moves the targets so the loops take the
mesh from there to the planned phases (the orchestrator's refinement).

One MZI of the model (``mesh.propagate``'s order) is

.. math:: T = K(e_2)\, \mathrm{diag}(t_3 e^{-j\theta}, t_4)\, K(e_1)\,
          \mathrm{diag}(t_1, t_2 e^{-j\phi})
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from .mesh import MeshLayout, MeshPhases, decompose, propagate
from .programming import brightest_reading, ProgrammingPlan, SectionTarget, section_ids
from .validation import check_unitary, unit_vector

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
MODEL_FORMAT = 'photonic_mesh.PassiveModel/1'


@dataclass(frozen=True)
class PassiveModel:
    """What a mesh's passive optics do: per site coupler errors and arm field transmissions.

    ``coupler_errors`` has shape ``(n_sites, 2)`` (rad, first and second
    coupler), ``arm_transmission`` ``(n_sites, 4)`` (field amplitude on the
    upper and lower input arms, then the upper and lower internal arms) and
    ``detector_gain`` ``(n_sites, 3)`` (the B2, C1, C2 detectors' gains
    relative to their nominal responsivity).
    """

    layout: MeshLayout
    coupler_errors: FloatArray
    arm_transmission: FloatArray
    detector_gain: FloatArray

    @classmethod
    def ideal(cls, layout: MeshLayout) -> 'PassiveModel':
        """Perfect couplers, lossless equal arms, equal detectors."""
        n = len(layout.sites)
        return cls(layout, np.zeros((n, 2)), np.ones((n, 4)), np.ones((n, 3)))

    def to_dict(self) -> dict:
        """Plain data (lists), e.g. for JSON; ``from_dict`` reads it back."""
        return {'format': MODEL_FORMAT, 'topology': self.layout.topology,
                'n_modes': self.layout.n_modes,
                'site_ids': [site.name for site in self.layout.sites],
                'coupler_errors_rad': self.coupler_errors.tolist(),
                'arm_transmission': self.arm_transmission.tolist(),
                'detector_gain': self.detector_gain.tolist()}

    @classmethod
    def from_dict(cls, data: dict, layout: MeshLayout) -> 'PassiveModel':
        """Read ``to_dict``'s data for ``layout``; ValueError says what does not fit."""
        if not isinstance(data, dict) or data.get('format') != MODEL_FORMAT:
            raise ValueError(f'not a passive model (expected "format": "{MODEL_FORMAT}")')
        names = [site.name for site in layout.sites]
        if data.get('site_ids') != names:
            raise ValueError(f'the model is of another mesh ({data.get("n_modes")} modes, '
                             f'{data.get("topology")}), not this {layout.n_modes}-mode '
                             f'{layout.topology} one')
        arrays = {}
        for key, width in (('coupler_errors_rad', 2), ('arm_transmission', 4),
                           ('detector_gain', 3)):
            try:
                array = np.asarray(data.get(key), dtype=float)
            except (TypeError, ValueError):
                array = np.empty(0)
            if array.shape != (len(names), width) or not np.all(np.isfinite(array)):
                raise ValueError(f'{key} must be {len(names)} rows of {width} finite numbers')
            arrays[key] = array
        if np.any(arrays['arm_transmission'] <= 0) or np.any(arrays['detector_gain'] <= 0):
            raise ValueError('arm transmissions and detector gains must be positive')
        return cls(layout, arrays['coupler_errors_rad'], arrays['arm_transmission'],
                   arrays['detector_gain'])

    def mzi(self, site: int, theta: float, phi: float) -> ComplexArray:
        """Transfer matrix of one site's MZI on this model."""
        return _transfers(self, np.array([theta]), np.array([phi]), np.array([site]))[0][0]


def _coupler(error: FloatArray) -> ComplexArray:
    """Couplers ``[[c, -j s], [-j s, c]]``, shape ``(n, 2, 2)``."""
    angle = np.pi / 4 + error
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([np.stack([c, -1j * s], -1), np.stack([-1j * s, c], -1)], -2)


def _transfers(model: PassiveModel, theta: FloatArray, phi: FloatArray,
               sites: NDArray[np.int64] | None = None
               ) -> tuple[ComplexArray, ComplexArray, ComplexArray]:
    """Each site's ``T``, ``dT/dtheta`` and ``dT/dphi``, shape ``(n, 2, 2)``."""
    index = np.arange(len(theta)) if sites is None else sites
    k1 = _coupler(model.coupler_errors[index, 0])
    k2 = _coupler(model.coupler_errors[index, 1])
    t = model.arm_transmission[index]
    e_theta, e_phi = np.exp(-1j * theta), np.exp(-1j * phi)
    zero = np.zeros_like(e_theta)
    inner = np.stack([np.stack([t[:, 2] * e_theta, zero], -1),
                      np.stack([zero, t[:, 3] + 0j], -1)], -2)
    d_inner = np.stack([np.stack([-1j * t[:, 2] * e_theta, zero], -1),
                        np.stack([zero, zero], -1)], -2)
    outer = np.stack([np.stack([t[:, 0] + 0j, zero], -1),
                      np.stack([zero, t[:, 1] * e_phi], -1)], -2)
    d_outer = np.stack([np.stack([zero, zero], -1),
                        np.stack([zero, -1j * t[:, 1] * e_phi], -1)], -2)
    return (k2 @ inner @ k1 @ outer, k2 @ d_inner @ k1 @ outer, k2 @ inner @ k1 @ d_outer)


def _columns(model: PassiveModel, theta: FloatArray, phi: FloatArray
             ) -> tuple[list[ComplexArray], tuple[ComplexArray, ComplexArray, ComplexArray]]:
    n = model.layout.n_modes
    rows = model.layout.rows
    blocks = _transfers(model, theta, phi)
    columns = []
    for group in model.layout.column_groups:
        matrix = np.eye(n, dtype=complex)
        for site in group:
            r = rows[site]
            matrix[r:r + 2, r:r + 2] = blocks[0][site]
        columns.append(matrix)
    return columns, blocks


def column_matrices(model: PassiveModel, theta: ArrayLike, phi: ArrayLike) -> list[ComplexArray]:
    """Each column's ``N x N`` matrix on the model, in light order."""
    return _columns(model, np.asarray(theta, float), np.asarray(phi, float))[0]


def model_unitary(model: PassiveModel, theta: ArrayLike, phi: ArrayLike) -> ComplexArray:
    """Return the matrix the mesh part (no output screen) implements on the model."""
    matrix = np.eye(model.layout.n_modes, dtype=complex)
    for column in column_matrices(model, theta, phi):
        matrix = column @ matrix
    return matrix


@dataclass(frozen=True)
class PhaseFit:
    """Phases fitted to a model, and how well the model then realises the target."""

    phases: MeshPhases
    model_fidelity: float
    iterations: int


def fit_phases(unitary: ArrayLike, model: PassiveModel, topology: str = 'clements',
               max_iterations: int = 50, start: MeshPhases | None = None) -> PhaseFit:
    r"""Phases that best realise ``unitary`` on ``model``, output phases included.

    Minimises ``|| s D(delta) M(theta, phi) - U ||_F^2`` (Levenberg-Marquardt)
    over every ``theta``, ``phi``, ``delta`` and a real scale ``s`` (a loss
    common to all paths is not programmable), starting from ``start`` or the
    ideal decomposition (a small change of target then keeps every phase
    near where it was, even at sites whose ``phi`` the target barely fixes).
    The Jacobian is exact: a site's derivative is
    ``L[:, r:r+2] dT R[r:r+2, :]`` with ``L``, ``R`` the products of the
    columns after and before it.
    """
    target = check_unitary(unitary)
    if start is None:
        start = decompose(target, topology)
    elif start.layout.topology != topology or start.layout.n_modes != target.shape[0]:
        raise ValueError(f'start phases are for a {start.layout.n_modes}-mode '
                         f'{start.layout.topology} mesh, the target is a '
                         f'{target.shape[0]}-mode {topology} one')
    return _fit(target, model, start, max_iterations)


def realised_phases(measured: ArrayLike, model: PassiveModel, planned: MeshPhases,
                    max_iterations: int = 50) -> PhaseFit:
    """Fit the phases a mesh really has to a matrix measured on it (verify's), near ``planned``.

    The measured matrix carries the output phases the chip cannot observe and
    the losses; the fit takes them as ``fit_phases`` does, starting from the
    planned phases with the output phases that align each measured row with
    the model's at ``planned`` (from the plan's output phases the fit can
    wander off: one 16 x 16 mesh ended hundreds of mrad from the truth).
    """
    matrix = np.asarray(measured, dtype=complex)
    n = planned.layout.n_modes
    if matrix.shape != (n, n) or not np.all(np.isfinite(matrix)):
        raise ValueError(f'the measured matrix must be {n} x {n} finite numbers, got shape '
                         f'{matrix.shape}')
    expected = model_unitary(model, planned.theta, planned.phi)
    delta = np.mod(-np.angle(np.sum(matrix * expected.conj(), axis=1)), 2 * np.pi)
    start = MeshPhases(planned.layout, planned.theta, planned.phi, delta)
    return _fit(matrix / np.linalg.norm(matrix) * np.sqrt(n), model, start, max_iterations)


def _fit(target: ComplexArray, model: PassiveModel, start: MeshPhases,
         max_iterations: int) -> PhaseFit:
    layout = start.layout
    n, n_sites = layout.n_modes, len(layout.sites)
    rows = layout.rows
    column_of = np.empty(n_sites, dtype=np.int64)
    for c, group in enumerate(layout.column_groups):
        column_of[group] = c

    def unpack(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        return x[:n_sites], x[n_sites:2 * n_sites], x[2 * n_sites:2 * n_sites + n], x[-1]

    def products(x: FloatArray) -> tuple[list[ComplexArray], list[ComplexArray],
                                         ComplexArray, tuple]:
        theta, phi, _, _ = unpack(x)
        columns, blocks = _columns(model, theta, phi)
        before = [np.eye(n, dtype=complex)]
        for column in columns[:-1]:
            before.append(column @ before[-1])
        after = [np.eye(n, dtype=complex)]
        for column in reversed(columns[1:]):
            after.append(after[-1] @ column)
        after.reverse()
        return before, after, columns[-1] @ before[-1], blocks

    def residual(x: FloatArray) -> FloatArray:
        _, _, delta, scale = unpack(x)
        mesh = products(x)[2]
        diff = scale * np.exp(-1j * delta)[:, None] * mesh - target
        return np.concatenate([diff.real.ravel(), diff.imag.ravel()])

    def jacobian(x: FloatArray) -> FloatArray:
        _, _, delta, scale = unpack(x)
        before, after, mesh, blocks = products(x)
        screen = scale * np.exp(-1j * delta)[:, None]
        jac = np.empty((n * n, x.size), dtype=complex)
        for site in range(n_sites):
            r, c = rows[site], column_of[site]
            left = screen * after[c][:, r:r + 2]
            right = before[c][r:r + 2, :]
            jac[:, site] = (left @ blocks[1][site] @ right).ravel()
            jac[:, n_sites + site] = (left @ blocks[2][site] @ right).ravel()
        screen_part = -1j * screen * mesh
        jac[:, 2 * n_sites:2 * n_sites + n] = 0
        for m in range(n):
            column = np.zeros((n, n), dtype=complex)
            column[m] = screen_part[m]
            jac[:, 2 * n_sites + m] = column.ravel()
        jac[:, -1] = (np.exp(-1j * delta)[:, None] * mesh).ravel()
        return np.concatenate([jac.real, jac.imag])

    mesh0 = model_unitary(model, start.theta, start.phi)
    scale0 = float(np.linalg.norm(target) / np.linalg.norm(mesh0))
    x0 = np.concatenate([start.theta, start.phi, start.output_phases, [scale0]])
    result = least_squares(residual, x0, jac=jacobian, method='lm',
                           max_nfev=max_iterations * (x0.size + 1))
    theta, phi, delta, _ = unpack(result.x)
    phases = MeshPhases(layout, np.mod(theta, 2 * np.pi), np.mod(phi, 2 * np.pi),
                        np.mod(delta, 2 * np.pi))
    realised = np.exp(-1j * phases.output_phases)[:, None] * model_unitary(
        model, phases.theta, phases.phi)
    overlap = abs(np.trace(target.conj().T @ realised)) ** 2
    fid = float(overlap / (np.linalg.norm(target) ** 2 * np.linalg.norm(realised) ** 2))
    return PhaseFit(phases, fid, int(result.nfev))


# A refinement moves no target further than this much phase as the plan's
# slope sees it: beyond, the linear step is not trusted (offset_targets).
MAX_OFFSET_RAD = 0.1


def offset_targets(plan: ProgrammingPlan, model: PassiveModel, planned: MeshPhases,
                   realised: MeshPhases, max_move_rad: float = MAX_OFFSET_RAD
                   ) -> ProgrammingPlan:
    """Return ``plan`` with every target moved so the loops take the mesh to ``planned``.

    The loops locked ``plan``'s targets and the mesh landed at ``realised``
    (``realised_phases``): the model reads each section off by a little (a
    detector's gain, a coupler), and each column's loops then also take up
    the error of the columns before it. Near the plan those offsets barely
    change, so each target moves by the PR the model reads at ``planned``
    minus the one it reads at ``realised``, on the plan's input vector, by
    at most ``max_move_rad`` times the section's slope there (a 16 x 16
    chip's section of slope 0.018 was asked to move 0.37 rad, and its column
    never settled), and within [0, 1]; the slopes stay.
    """
    reads = [dict(zip(section_ids(phases), section_prs(phases, model, plan.calibration_vector)))
             for phases in (planned, realised)]
    targets = []
    for t in plan.targets:
        limit = max_move_rad * t.observability
        move = np.clip(reads[0][t.section_id] - reads[1][t.section_id], -limit, limit)
        targets.append(replace(t, target_pr=float(np.clip(t.target_pr + move, 0.0, 1.0))))
    return replace(plan, targets=tuple(targets))


def phases_for(unitary: ArrayLike, topology: str, model: PassiveModel | None = None
               ) -> MeshPhases:
    """Return the phases to program: the ideal decomposition, or fitted to a measured mesh."""
    if model is None:
        return decompose(unitary, topology)
    return fit_phases(unitary, model, topology).phases


def device_prs(phases: MeshPhases, model: PassiveModel, inputs: ArrayLike
               ) -> tuple[FloatArray, FloatArray]:
    """PR(B), PR(C) as the model's detectors read them, shape ``(n_sites, ...)``."""
    inputs = np.asarray(inputs, dtype=complex)
    fields = propagate(phases, inputs, model.coupler_errors, model.arm_transmission)
    shape = (-1,) + (1,) * (inputs.ndim - 1)
    gain = [model.detector_gain[:, k].reshape(shape) for k in range(3)]
    b2 = gain[0] * np.abs(fields.b2) ** 2
    c1, c2 = gain[1] * np.abs(fields.c1) ** 2, gain[2] * np.abs(fields.c2) ** 2
    total = np.where(c1 + c2 > 0, c1 + c2, 1.0)
    return b2 / total, c1 / total


def section_prs(phases: MeshPhases, model: PassiveModel, vector: ArrayLike) -> FloatArray:
    """Every section's PR as the model's detectors read it, in ``section_ids`` order."""
    pr_b, pr_c = device_prs(phases, model, vector)
    return np.stack([pr_b, pr_c], axis=1).ravel()


def device_slopes(phases: MeshPhases, model: PassiveModel, inputs: ArrayLike,
                  group: NDArray[np.int64], step: float = 1e-6) -> FloatArray:
    """``dPR_B/dphi`` and ``dPR_C/dtheta`` of the sites of one column, shape ``(2, n, ...)``.

    Central differences; a column's sites share no waveguide, so moving all
    their phases at once moves each site's readings only by its own.
    """
    slopes = []
    for k, name in enumerate(('phi', 'theta')):
        moved = []
        for sign in (1, -1):
            shifted = {'theta': phases.theta.copy(), 'phi': phases.phi.copy()}
            shifted[name][group] += sign * step
            changed = MeshPhases(phases.layout, output_phases=phases.output_phases, **shifted)
            moved.append(device_prs(changed, model, inputs)[k][group])
        slopes.append((moved[0] - moved[1]) / (2 * step))
    return np.stack(slopes)


def plan_device_targets(phases: MeshPhases, model: PassiveModel,
                        calibration_vector: ArrayLike, step: float = 1e-6) -> ProgrammingPlan:
    """Every section's target PR and slope sign on the model (``programming.plan_targets``'s twin).

    Slopes are central differences of each section's PR in its own phase,
    one column at a time (``device_slopes``).
    """
    vector = unit_vector(calibration_vector, phases.layout.n_modes, 'calibration vector')
    slopes = np.empty((len(phases.layout.sites), 2))
    for group in phases.layout.column_groups:
        slopes[group] = device_slopes(phases, model, vector, group, step).T
    prs = section_prs(phases, model, vector)
    derivatives = slopes.ravel()
    targets = tuple(
        SectionTarget(section_id, float(np.clip(pr, 0.0, 1.0)), 1 if d >= 0 else -1, float(abs(d)))
        for section_id, pr, d in zip(section_ids(phases), prs, derivatives))
    fields = propagate(phases, vector, model.coupler_errors, model.arm_transmission)
    return ProgrammingPlan(vector, targets, brightest_reading(vector, fields))
