"""Per-section targets and the calibration-vector chooser (paper Sec. 5, DESIGN.md).

Every figure the planner reports is recomputed here from first principles:
power ratios from the fields that ``propagate`` gives at each site, slopes
and observabilities by finite differences of re-propagated meshes.
"""

import dataclasses

import numpy as np
from photonic_mesh.mesh import decompose, MeshPhases, mesh_unitary, propagate
from photonic_mesh.metrics import fidelity_free_output_phases, wrap_phase
from photonic_mesh.mzi import mzi_transfer, section_response
from photonic_mesh.programming import (choose_calibration_vector, observabilities,
                                       plan_targets, section_ids)
import pytest
from scipy.optimize import brentq
from scipy.stats import unitary_group

PAPER_T = mzi_transfer(0.15 * np.pi, 1.8 * np.pi)
PAPER_INPUT = np.array([1.0, 1.0]) / np.sqrt(2)
FD_STEP = 1e-6

CASES = [(3, 'clements'), (4, 'clements'), (6, 'clements'), (4, 'reck'), (5, 'reck')]
CASE_IDS = [f'{topology}-N{n}' for n, topology in CASES]


def random_vector(n_modes: int, rng: np.random.Generator) -> np.ndarray:
    vector = rng.standard_normal(n_modes) + 1j * rng.standard_normal(n_modes)
    return vector / np.linalg.norm(vector)


def site_power_ratios(phases: MeshPhases, vector: np.ndarray) -> np.ndarray:
    """``[PR(B), PR(C)]`` of every site, interleaved like the plan, from the raw fields."""
    fields = propagate(phases, vector)
    total = np.abs(fields.c1) ** 2 + np.abs(fields.c2) ** 2
    ratios = np.empty(2 * len(phases.layout.sites))
    ratios[0::2] = np.abs(fields.b2) ** 2 / total
    ratios[1::2] = np.abs(fields.c1) ** 2 / total
    return ratios


def perturbed(phases: MeshPhases, site: int, which: str, delta: float) -> MeshPhases:
    values = getattr(phases, which).copy()
    values[site] += delta
    return dataclasses.replace(phases, **{which: values})


def finite_difference_slopes(phases: MeshPhases, vector: np.ndarray) -> np.ndarray:
    """``dPR/dphase`` of each section with respect to its own heater."""
    slopes = np.empty(2 * len(phases.layout.sites))
    for site in range(len(phases.layout.sites)):
        for offset, which in ((0, 'phi'), (1, 'theta')):
            section = 2 * site + offset
            up = site_power_ratios(perturbed(phases, site, which, FD_STEP), vector)[section]
            down = site_power_ratios(perturbed(phases, site, which, -FD_STEP), vector)[section]
            slopes[section] = (up - down) / (2 * FD_STEP)
    return slopes


# --- the paper's gate ------------------------------------------------------------------

def test_paper_gate_targets():
    """Sec. 4.3: PR(B) = 0.2061 and PR(C) = 0.6836, both on positive slopes.

    ``decompose`` of Eq. 1's T returns the paper's own representative here
    (theta = 0.15 pi, phi = 1.8 pi, output phases 0 mod 2 pi), so the
    targets are exactly the paper's.
    """
    phases = decompose(PAPER_T)
    np.testing.assert_allclose(mesh_unitary(phases), PAPER_T, atol=1e-12)
    assert wrap_phase(phases.theta[0] - 0.15 * np.pi) == pytest.approx(0.0, abs=1e-12)
    assert wrap_phase(phases.phi[0] - 1.8 * np.pi) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(wrap_phase(phases.output_phases), 0.0, atol=1e-12)
    plan = plan_targets(phases, PAPER_INPUT)
    targets = plan.by_id()
    assert set(targets) == {'mzi_c0_r0_phi', 'mzi_c0_r0_theta'}
    assert targets['mzi_c0_r0_phi'].target_pr == pytest.approx(0.2061, abs=1e-4)
    assert targets['mzi_c0_r0_phi'].slope == 1
    assert targets['mzi_c0_r0_theta'].target_pr == pytest.approx(0.6836, abs=1e-4)
    assert targets['mzi_c0_r0_theta'].slope == 1
    np.testing.assert_allclose(plan.calibration_vector, PAPER_INPUT, atol=1e-15)


def test_paper_gate_targets_are_independent_of_the_output_representative():
    """Output phases do not change what the sections see: same targets for D T."""
    screened = np.diag(np.exp(1j * np.array([0.4, -1.3]))) @ PAPER_T
    plan = plan_targets(decompose(screened), PAPER_INPUT).by_id()
    assert plan['mzi_c0_r0_phi'].target_pr == pytest.approx(0.2061, abs=1e-4)
    assert plan['mzi_c0_r0_theta'].target_pr == pytest.approx(0.6836, abs=1e-4)
    assert plan['mzi_c0_r0_phi'].slope == plan['mzi_c0_r0_theta'].slope == 1


# --- consistency with the fields --------------------------------------------------------

@pytest.mark.parametrize('n_modes, topology', CASES, ids=CASE_IDS)
def test_targets_match_propagated_fields_and_finite_differences(n_modes, topology, rng):
    phases = decompose(unitary_group.rvs(n_modes, random_state=rng), topology)
    vector = random_vector(n_modes, rng)
    plan = plan_targets(phases, vector)
    assert [t.section_id for t in plan.targets] == section_ids(phases)
    prs = np.array([t.target_pr for t in plan.targets])
    slopes = np.array([t.slope for t in plan.targets])
    observed = np.array([t.observability for t in plan.targets])
    np.testing.assert_allclose(prs, site_power_ratios(phases, vector), atol=1e-12)
    assert set(slopes) <= {-1, 1}
    numeric = finite_difference_slopes(phases, vector)
    np.testing.assert_allclose(observed, np.abs(numeric), atol=1e-7)
    clear = np.abs(numeric) > 1e-4
    assert clear.sum() >= len(numeric) // 2
    np.testing.assert_array_equal(slopes[clear], np.sign(numeric[clear]))
    assert plan.min_observability == pytest.approx(observed.min(), abs=0)
    np.testing.assert_allclose(observabilities(phases, vector[:, None])[:, 0], observed,
                               atol=1e-14)


@pytest.mark.parametrize('n_modes, topology', CASES, ids=CASE_IDS)
def test_observability_sits_on_the_sinusoid_and_within_its_bounds(n_modes, topology, rng):
    """phi: ``(PR_B - 1/2)^2 + obs^2 = (|E1||E2|/P_T)^2``; theta: ``= PR_B (1 - PR_B)``."""
    phases = decompose(unitary_group.rvs(n_modes, random_state=rng), topology)
    vector = random_vector(n_modes, rng)
    plan = plan_targets(phases, vector)
    fields = propagate(phases, vector)
    total = np.abs(fields.a1) ** 2 + np.abs(fields.a2) ** 2
    phi_amplitude = np.abs(fields.a1) * np.abs(fields.a2) / total
    pr_b = np.array([t.target_pr for t in plan.targets[0::2]])
    pr_c = np.array([t.target_pr for t in plan.targets[1::2]])
    obs_phi = np.array([t.observability for t in plan.targets[0::2]])
    obs_theta = np.array([t.observability for t in plan.targets[1::2]])
    np.testing.assert_allclose((pr_b - 0.5) ** 2 + obs_phi ** 2, phi_amplitude ** 2,
                               atol=1e-12)
    np.testing.assert_allclose((pr_c - 0.5) ** 2 + obs_theta ** 2, pr_b * (1 - pr_b),
                               atol=1e-12)
    assert np.all(obs_phi <= phi_amplitude + 1e-12)
    assert np.all(obs_theta <= np.sqrt(pr_b * (1 - pr_b)) + 1e-12)
    assert np.all(np.array([obs_phi, obs_theta]) <= 0.5 + 1e-12)


def test_targets_do_not_depend_on_power_or_global_phase_of_the_vector(rng):
    """Targets are power ratios, independent of the on-chip power (paper Sec. 2.1)."""
    phases = decompose(unitary_group.rvs(5, random_state=rng))
    vector = random_vector(5, rng)
    plan = plan_targets(phases, vector)
    scaled = plan_targets(phases, 3.7e-3 * np.exp(1.1j) * vector)
    assert [t.section_id for t in scaled.targets] == [t.section_id for t in plan.targets]
    assert [t.slope for t in scaled.targets] == [t.slope for t in plan.targets]
    for name in ('target_pr', 'observability'):
        np.testing.assert_allclose([getattr(t, name) for t in scaled.targets],
                                   [getattr(t, name) for t in plan.targets], atol=1e-12)
    assert np.linalg.norm(scaled.calibration_vector) == pytest.approx(1.0, abs=1e-14)


# --- locking every section to its target reproduces the mesh -------------------------------

def _lock(response_pr, target, slope):
    """Phase in ``[0, 2 pi)`` where ``response_pr`` crosses ``target`` with slope ``slope``."""
    grid = np.linspace(0, 2 * np.pi, 257)
    values = np.array([response_pr(x) for x in grid]) - target
    roots = []
    for left, right, f_left, f_right in zip(grid, grid[1:], values, values[1:]):
        if f_left == 0 or f_left * f_right < 0:
            if np.sign(f_right - f_left) == slope:
                roots.append(brentq(lambda x: response_pr(x) - target, left, right,
                                    xtol=1e-14))
    assert len(roots) == 1, f'expected one crossing on slope {slope}, got {roots}'
    return roots[0]


@pytest.mark.parametrize('n_modes, topology', [(4, 'clements'), (6, 'clements'), (4, 'reck')],
                         ids=['clements-N4', 'clements-N6', 'reck-N4'])
def test_locking_every_section_reproduces_the_target_up_to_output_phases(n_modes, topology,
                                                                         rng):
    """Sec. 5: sections that reach their PR on their slope give the target's phi and theta.

    The loops are emulated site by site in light order: each section's
    heater is solved from its own sensor reading only, with the upstream
    columns already locked, starting from an unprogrammed mesh.
    """
    unitary = unitary_group.rvs(n_modes, random_state=rng)
    target = decompose(unitary, topology)
    vector = choose_calibration_vector(target, rng, n_random=200, n_refine=2).vector
    plan = plan_targets(target, vector)
    n_sites = len(target.layout.sites)
    chip = MeshPhases(target.layout, np.zeros(n_sites), np.zeros(n_sites), np.zeros(n_modes))
    for site in range(n_sites):
        fields = propagate(chip, vector)
        a1, a2 = fields.a1[site], fields.a2[site]
        phi_target, theta_target = plan.targets[2 * site], plan.targets[2 * site + 1]
        phi = _lock(lambda x: float(section_response(a1, a2, 0.0, x).pr_b),
                    phi_target.target_pr, phi_target.slope)
        theta = _lock(lambda x: float(section_response(a1, a2, x, phi).pr_c),
                      theta_target.target_pr, theta_target.slope)
        chip = perturbed(perturbed(chip, site, 'phi', phi), site, 'theta', theta)
    assert np.max(np.abs(wrap_phase(chip.phi - target.phi))) < 1e-8
    assert np.max(np.abs(wrap_phase(chip.theta - target.theta))) < 1e-8
    programmed = mesh_unitary(chip)
    assert fidelity_free_output_phases(unitary, programmed) == pytest.approx(1.0, abs=1e-12)
    # Only the output phase screen is left: programmed U^H is diagonal and unimodular.
    residual = programmed @ unitary.conj().T
    np.testing.assert_allclose(np.abs(residual), np.eye(n_modes), atol=1e-8)


# --- dark and extremal sections ----------------------------------------------------------

@pytest.mark.parametrize('topology, lit_mode', [('clements', 0), ('reck', 3)],
                         ids=['clements-lit0', 'reck-lit3'])
def test_identity_with_one_lit_input_is_unobservable(topology, lit_mode, rng):
    """``U = I`` with one lit input: some MZIs get no light, the lit ones sit on extrema."""
    phases = decompose(np.eye(4), topology)
    vector = np.eye(4)[lit_mode]
    plan = plan_targets(phases, vector)
    fields = propagate(phases, vector)
    # Leakage through cos(pi/2) ~ 6e-17 leaves ~1e-32 of power: no light at all.
    dark = np.abs(fields.a1) ** 2 + np.abs(fields.a2) ** 2 < 1e-28
    assert dark.any() and not dark.all()
    for site in np.flatnonzero(dark):
        for target in plan.targets[2 * site:2 * site + 2]:
            assert target.observability == 0.0
            assert target.target_pr == 0.5
    # Every lit phi section has one dark input: phi is invisible (DESIGN.md).
    lit_phi = [plan.targets[2 * site] for site in np.flatnonzero(~dark)]
    assert max(t.observability for t in lit_phi) < 1e-12
    assert plan.min_observability == 0.0
    # A generic vector makes the same mesh observable.
    generic = plan_targets(phases, random_vector(4, rng))
    assert generic.min_observability > 1e-3


def test_target_on_an_extremum_has_vanishing_observability():
    """Equal powers with ``chi + phi = pi/2``: PR(B) = 1 is the sinusoid's maximum."""
    phases = decompose(PAPER_T)
    chi = np.pi / 2 - phases.phi[0]
    vector = np.array([1.0, np.exp(-1j * chi)]) / np.sqrt(2)
    targets = plan_targets(phases, vector).by_id()
    assert targets['mzi_c0_r0_phi'].target_pr == pytest.approx(1.0, abs=1e-12)
    assert targets['mzi_c0_r0_phi'].observability < 1e-7
    # All the light is in B2, so the theta section has nothing to interfere either.
    assert targets['mzi_c0_r0_theta'].observability < 1e-7
    # The paper's own calibration vector keeps both sections well observable.
    paper = plan_targets(phases, PAPER_INPUT)
    assert paper.min_observability > 0.3


# --- calibration-vector chooser ------------------------------------------------------------

CHOOSER_CASES = ([('clements', 4, seed) for seed in range(4)]
                 + [('clements', 8, seed) for seed in range(4)]
                 + [('clements', 16, seed) for seed in range(3)]
                 + [('reck', 6, 0), ('reck', 8, 1)])


@pytest.mark.parametrize('topology, n_modes, seed', CHOOSER_CASES,
                         ids=[f'{t}-N{n}-seed{s}' for t, n, s in CHOOSER_CASES])
def test_chooser_beats_uniform_and_best_of_1000_random(topology, n_modes, seed):
    phases = decompose(unitary_group.rvs(n_modes, random_state=np.random.default_rng(seed)),
                       topology)
    choice = choose_calibration_vector(phases, np.random.default_rng(1000 + seed))
    independent = np.random.default_rng(5000 + seed)
    draws = (independent.standard_normal((n_modes, 1000))
             + 1j * independent.standard_normal((n_modes, 1000)))
    draws /= np.linalg.norm(draws, axis=0, keepdims=True)
    best_random = observabilities(phases, draws).min(axis=0).max()
    uniform = observabilities(phases, np.ones((n_modes, 1))).min()
    assert choice.min_observability > uniform
    assert choice.min_observability > best_random
    assert choice.uniform_min_observability == pytest.approx(uniform, rel=1e-9, abs=1e-15)
    assert choice.min_observability >= choice.best_random_min_observability
    assert np.linalg.norm(choice.vector) == pytest.approx(1.0, abs=1e-12)
    recomputed = observabilities(phases, choice.vector[:, None]).min()
    assert choice.min_observability == pytest.approx(recomputed, rel=1e-12)
    assert plan_targets(phases, choice.vector).min_observability == pytest.approx(
        recomputed, rel=1e-12)


def test_chooser_is_reproducible_with_the_same_seed():
    phases = decompose(unitary_group.rvs(4, random_state=np.random.default_rng(3)))
    first = choose_calibration_vector(phases, np.random.default_rng(11), n_random=100)
    second = choose_calibration_vector(phases, np.random.default_rng(11), n_random=100)
    np.testing.assert_array_equal(first.vector, second.vector)
    assert first.n_random == 100


# --- bad calibration vectors -----------------------------------------------------------------

BAD_VECTORS = {
    'too-short': ([1.0, 0.0], r'shape \(3,\), got \(2,\)'),
    'too-long': ([1.0, 0.0, 0.0, 0.0], r'shape \(3,\), got \(4,\)'),
    'matrix': ([[1.0, 0.0, 0.0]], r'shape \(3,\), got \(1, 3\)'),
    'nan': ([np.nan, 1.0, 0.0], 'NaN or infinite'),
    'inf': ([1.0, np.inf, 0.0], 'NaN or infinite'),
    'zero': ([0.0, 0.0, 0.0], 'carries no light'),
    'string': ('abc', 'vector of numbers'),
}


@pytest.mark.parametrize('name', list(BAD_VECTORS))
def test_plan_rejects_bad_calibration_vectors(name):
    vector, message = BAD_VECTORS[name]
    phases = decompose(np.eye(3))
    with pytest.raises(ValueError, match=f'calibration vector.*{message}'):
        plan_targets(phases, vector)
