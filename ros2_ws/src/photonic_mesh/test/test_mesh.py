"""Clements and Reck meshes: layout, decompose-then-recompose, propagation, input checks.

The decomposition is cross-checked against the PyPI ``interferometer``
package (Clements' own reference code). Its beam splitter differs from the
paper's MZI, so phases are not compared, only rebuilt matrices and layouts.
"""

from collections import Counter
import dataclasses

import interferometer
import numpy as np
from photonic_mesh.mesh import (decompose, MeshPhases, mesh_layout, mesh_unitary, MziSite,
                                propagate, TOPOLOGIES)
from photonic_mesh.mzi import mzi_transfer
import pytest
from scipy.linalg import dft
from scipy.stats import unitary_group

SIZES = [2, 3, 4, 5, 8, 16, 32]
REBUILD_ATOL = 1e-10


def haar_unitary(n_modes: int, rng: np.random.Generator) -> np.ndarray:
    return unitary_group.rvs(n_modes, random_state=rng)


def random_phases(n_modes: int, topology: str, rng: np.random.Generator) -> MeshPhases:
    layout = mesh_layout(n_modes, topology)
    n_sites = len(layout.sites)
    return MeshPhases(layout, rng.uniform(0, 2 * np.pi, n_sites),
                      rng.uniform(0, 2 * np.pi, n_sites), rng.uniform(0, 2 * np.pi, n_modes))


def embedded(n_modes: int, row: int, block: np.ndarray) -> np.ndarray:
    full = np.eye(n_modes, dtype=complex)
    full[row:row + 2, row:row + 2] = block
    return full


def columns_of(layout) -> list[list[int]]:
    """Site indices of each column, in column order (from the sites alone)."""
    return [[i for i, s in enumerate(layout.sites) if s.column == column]
            for column in range(layout.n_columns)]


def max_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)))


# --- decompose then recompose --------------------------------------------------------

@pytest.mark.parametrize('topology', TOPOLOGIES)
@pytest.mark.parametrize('n_modes', SIZES, ids=[f'N{n}' for n in SIZES])
def test_decompose_rebuilds_haar_unitary(n_modes, topology, rng):
    for _ in range(2 if n_modes <= 8 else 1):
        unitary = haar_unitary(n_modes, rng)
        phases = decompose(unitary, topology)
        assert phases.layout == mesh_layout(n_modes, topology)
        assert phases.theta.shape == phases.phi.shape == (n_modes * (n_modes - 1) // 2,)
        assert phases.output_phases.shape == (n_modes,)
        assert np.all(np.isfinite(phases.theta)) and np.all(np.isfinite(phases.phi))
        assert max_error(mesh_unitary(phases), unitary) < REBUILD_ATOL


def _swap_pairs(n_modes):
    order = np.arange(n_modes).reshape(-1, 2)[:, ::-1].ravel()
    return np.eye(n_modes)[order]


SPECIAL = {
    'identity-4': np.eye(4),
    'identity-7': np.eye(7),
    'minus-identity-3': -np.eye(3),
    'swap-2': np.eye(2)[[1, 0]],
    'swap-pairs-6': _swap_pairs(6),
    'cyclic-shift-5': np.roll(np.eye(5), 1, axis=0),
    'reversal-6': np.eye(6)[::-1],
    'permutation-8': np.eye(8)[[3, 7, 0, 5, 1, 6, 2, 4]],
    'diagonal-phases-5': np.diag(np.exp(1j * np.array([0.3, -2.0, 3.1, 1.0, -0.7]))),
    'dft-3': dft(3, scale='sqrtn'),
    'dft-8': dft(8, scale='sqrtn'),
    'dft-16': dft(16, scale='sqrtn'),
    'paper-gate-in-4': embedded(4, 1, mzi_transfer(0.15 * np.pi, 1.8 * np.pi)),
    'hadamard-4': np.kron([[1, 1], [1, -1]], [[1, 1], [1, -1]]) / 2.0,
}


@pytest.mark.parametrize('topology', TOPOLOGIES)
@pytest.mark.parametrize('name', list(SPECIAL))
def test_decompose_rebuilds_special_matrices(name, topology):
    unitary = SPECIAL[name].astype(complex)
    phases = decompose(unitary, topology)
    assert max_error(mesh_unitary(phases), unitary) < REBUILD_ATOL


@pytest.mark.parametrize('topology', TOPOLOGIES)
@pytest.mark.parametrize('n_modes', [2, 5, 8], ids=['N2', 'N5', 'N8'])
def test_any_phases_give_a_unitary_that_decomposes_back(n_modes, topology, rng):
    phases = random_phases(n_modes, topology, rng)
    unitary = mesh_unitary(phases)
    assert max_error(unitary.conj().T @ unitary, np.eye(n_modes)) < 1e-12
    assert max_error(mesh_unitary(decompose(unitary, topology)), unitary) < REBUILD_ATOL


def test_decompose_accepts_nested_lists_and_real_matrices():
    phases = decompose([[0, 1], [1, 0]])
    assert max_error(mesh_unitary(phases), np.array([[0, 1], [1, 0]])) < REBUILD_ATOL


def test_decompose_tolerance_is_explicit(rng):
    unitary = haar_unitary(4, rng)
    slightly_off = unitary * (1 + 1e-6)
    with pytest.raises(ValueError, match='not unitary'):
        decompose(slightly_off)
    phases = decompose(slightly_off, atol=1e-5)
    assert max_error(mesh_unitary(phases), unitary) < 1e-5


# --- layout -------------------------------------------------------------------------

@pytest.mark.parametrize('topology', TOPOLOGIES)
@pytest.mark.parametrize('n_modes', SIZES, ids=[f'N{n}' for n in SIZES])
def test_layout_counts_order_and_parity(n_modes, topology):
    layout = mesh_layout(n_modes, topology)
    sites = layout.sites
    assert layout.topology == topology and layout.n_modes == n_modes
    assert len(sites) == n_modes * (n_modes - 1) // 2
    assert len(set(sites)) == len(sites)
    assert list(sites) == sorted(sites, key=lambda s: (s.column, s.row))
    assert all(0 <= s.row <= n_modes - 2 for s in sites)
    # Every MZI sits in a column of its row's parity, so no two in a column share a mode.
    assert all(s.column % 2 == s.row % 2 for s in sites)
    for group in columns_of(layout):
        assert group, 'a column without MZIs'
        rows = sorted(sites[i].row for i in group)
        assert all(b - a >= 2 for a, b in zip(rows, rows[1:]))
    if topology == 'clements':
        expected_depth = n_modes if n_modes > 2 else 1
    else:
        expected_depth = 2 * n_modes - 3
    assert layout.n_columns == expected_depth


@pytest.mark.parametrize('n_modes', [3, 4, 5, 8], ids=['N3', 'N4', 'N5', 'N8'])
def test_clements_columns_are_full(n_modes):
    """Rectangular mesh: column ``c`` holds every row of parity ``c % 2``."""
    layout = mesh_layout(n_modes, 'clements')
    assert layout.n_columns == n_modes
    for column, group in enumerate(columns_of(layout)):
        rows = [layout.sites[i].row for i in group]
        assert rows == list(range(column % 2, n_modes - 1, 2))


@pytest.mark.parametrize('n_modes', [3, 4, 6, 9], ids=['N3', 'N4', 'N6', 'N9'])
def test_reck_rows_form_a_triangle(n_modes):
    counts = Counter(site.row for site in mesh_layout(n_modes, 'reck').sites)
    assert counts == {row: n_modes - 1 - row for row in range(n_modes - 1)}


def test_site_names_and_lookup():
    assert MziSite(column=2, row=1).name == 'mzi_c2_r1'
    layout = mesh_layout(4, 'clements')
    names = [s.name for s in layout.sites]
    assert names == ['mzi_c0_r0', 'mzi_c0_r2', 'mzi_c1_r1', 'mzi_c2_r0', 'mzi_c2_r2', 'mzi_c3_r1']
    assert layout.site_index(2, 2) == 4
    with pytest.raises(KeyError):
        layout.site_index(1, 0)


# --- propagation ---------------------------------------------------------------------

@pytest.mark.parametrize('topology', TOPOLOGIES)
@pytest.mark.parametrize('n_modes', [2, 4, 7, 16], ids=['N2', 'N4', 'N7', 'N16'])
def test_propagate_batch_equals_matrix_product(n_modes, topology, rng):
    phases = random_phases(n_modes, topology, rng)
    unitary = mesh_unitary(phases)
    inputs = rng.standard_normal((n_modes, 9)) + 1j * rng.standard_normal((n_modes, 9))
    fields = propagate(phases, inputs)
    assert max_error(fields.outputs, unitary @ inputs) < 1e-12
    assert max_error(fields.outputs,
                     np.exp(-1j * phases.output_phases)[:, None] * fields.before_screen) < 1e-12
    # A single vector and a batch with extra axes give the same products.
    assert max_error(propagate(phases, inputs[:, 3]).outputs, unitary @ inputs[:, 3]) < 1e-12
    stacked = inputs[:, :8].reshape(n_modes, 2, 4)
    assert max_error(propagate(phases, stacked).outputs,
                     np.einsum('ij,jab->iab', unitary, stacked)) < 1e-12


@pytest.mark.parametrize('topology', TOPOLOGIES)
def test_propagate_with_splitting_errors_equals_product_of_site_matrices(topology, rng):
    n_modes = 5
    phases = random_phases(n_modes, topology, rng)
    errors = rng.normal(0, 0.05, (len(phases.layout.sites), 2))
    expected = np.eye(n_modes, dtype=complex)
    for k, site in enumerate(phases.layout.sites):  # column order is light order
        gate = mzi_transfer(phases.theta[k], phases.phi[k], tuple(errors[k]))
        expected = embedded(n_modes, site.row, gate) @ expected
    expected = np.diag(np.exp(-1j * phases.output_phases)) @ expected
    actual = propagate(phases, np.eye(n_modes), splitting_errors=errors).outputs
    assert max_error(actual, expected) < 1e-12
    assert max_error(actual.conj().T @ actual, np.eye(n_modes)) < 1e-12


@pytest.mark.parametrize('topology', TOPOLOGIES)
def test_site_inputs_are_upstream_outputs_and_power_is_conserved(topology, rng):
    """A column's C fields are the next MZIs' A fields (what their detectors measure)."""
    n_modes = 6
    phases = random_phases(n_modes, topology, rng)
    vector = rng.standard_normal(n_modes) + 1j * rng.standard_normal(n_modes)
    fields = propagate(phases, vector)
    on_mode = list(vector)
    for k, site in enumerate(phases.layout.sites):
        assert fields.a1[k] == pytest.approx(on_mode[site.row], abs=1e-12)
        assert fields.a2[k] == pytest.approx(on_mode[site.row + 1], abs=1e-12)
        power_in = abs(fields.a1[k]) ** 2 + abs(fields.a2[k]) ** 2
        assert abs(fields.b1[k]) ** 2 + abs(fields.b2[k]) ** 2 == pytest.approx(power_in)
        assert abs(fields.c1[k]) ** 2 + abs(fields.c2[k]) ** 2 == pytest.approx(power_in)
        on_mode[site.row], on_mode[site.row + 1] = fields.c1[k], fields.c2[k]
    np.testing.assert_allclose(fields.before_screen, on_mode, atol=1e-12)


def test_propagate_rejects_wrong_number_of_modes(rng):
    phases = random_phases(4, 'clements', rng)
    with pytest.raises(ValueError, match='3 modes.*has 4'):
        propagate(phases, np.ones(3))


def test_decompose_does_not_modify_its_input(rng):
    unitary = haar_unitary(5, rng)
    copy = unitary.copy()
    decompose(unitary)
    np.testing.assert_array_equal(unitary, copy)


def test_phases_are_a_frozen_record(rng):
    phases = random_phases(3, 'clements', rng)
    with pytest.raises(dataclasses.FrozenInstanceError):
        phases.theta = np.zeros(3)


# --- bad input ------------------------------------------------------------------------

_RANDOM_COMPLEX = np.random.default_rng(7).standard_normal((3, 3, 2)) @ np.array([1, 1j])

BAD_MATRICES = {
    'non-square': (np.ones((2, 3)), r'square \(N x N\), got shape \(2, 3\)'),
    'one-by-one': (np.eye(1), r'at least 2 x 2, got 1 x 1'),
    'three-d': (np.ones((2, 2, 2)), r'square \(N x N\), got shape \(2, 2, 2\)'),
    'vector': (np.ones(4), r'square \(N x N\), got shape \(4,\)'),
    'twice-identity': (2 * np.eye(3), r'not unitary: max \|U\^H U - I\| = 3'),
    'random-complex': (_RANDOM_COMPLEX, 'not unitary'),
    'nan': (np.array([[np.nan, 0], [0, 1]]), 'NaN or infinite'),
    'inf': (np.array([[1, 0], [0, np.inf]]), 'NaN or infinite'),
    'string': ('identity', 'array of numbers'),
    'strings': ([['1', 'a'], ['b', '1']], 'array of numbers'),
    'ragged': ([[1, 0], [0]], 'array of numbers'),
}


@pytest.mark.parametrize('name', list(BAD_MATRICES))
def test_decompose_rejects_bad_matrices_with_a_clear_message(name):
    matrix, message = BAD_MATRICES[name]
    with pytest.raises(ValueError, match=message):
        decompose(matrix)


@pytest.mark.parametrize('topology', ['rectangular', 'Clements', '', 'triangle'])
def test_unknown_topology_is_rejected(topology):
    with pytest.raises(ValueError, match='unknown topology.*clements, reck'):
        decompose(np.eye(3), topology)
    with pytest.raises(ValueError, match='unknown topology'):
        mesh_layout(3, topology)


@pytest.mark.parametrize('n_modes', [1, 0, -3, 2.5, '4'], ids=['1', '0', 'neg', 'float', 'str'])
def test_layout_needs_an_integer_of_at_least_two_modes(n_modes):
    with pytest.raises(ValueError, match='integer number of modes >= 2'):
        mesh_layout(n_modes)


# --- cross-check with the interferometer package ---------------------------------------

def _their_decomposition(unitary, topology):
    if topology == 'clements':
        return interferometer.square_decomposition(unitary)
    return interferometer.triangle_decomposition(unitary)


def _scheduled_sites(rows):
    """Place beam splitters (light order) at the earliest free column."""
    next_free = Counter()
    sites = set()
    for row in rows:
        column = max(next_free[row], next_free[row + 1])
        next_free[row] = next_free[row + 1] = column + 1
        sites.add((column, row))
    return sites


@pytest.mark.parametrize('topology', TOPOLOGIES)
@pytest.mark.parametrize('n_modes', [2, 3, 4, 5, 8, 12],
                         ids=['N2', 'N3', 'N4', 'N5', 'N8', 'N12'])
def test_agrees_with_interferometer_package(n_modes, topology, rng):
    """Both rebuild the same U with the same number of MZIs on each pair of modes.

    ``interferometer`` lists beam splitters in light order on 1-based modes
    ``(mode1, mode1 + 1)``. Its Clements mesh, scheduled column by column,
    is exactly our layout. Its Reck triangle is the mirror image of ours
    (most MZIs on the bottom pair rather than the top): both are Reck
    triangles of depth ``2N - 3``; the orientation is a convention.
    """
    unitary = haar_unitary(n_modes, rng)
    theirs = _their_decomposition(unitary, topology)
    ours = decompose(unitary, topology)
    their_matrix = theirs.calculate_transformation()
    assert max_error(their_matrix, unitary) < REBUILD_ATOL
    assert max_error(mesh_unitary(ours), their_matrix) < REBUILD_ATOL
    assert all(bs.mode2 == bs.mode1 + 1 for bs in theirs.BS_list)
    their_rows = [bs.mode1 - 1 for bs in theirs.BS_list]
    our_sites = {(s.column, s.row) for s in ours.layout.sites}
    if topology == 'clements':
        assert Counter(their_rows) == Counter(s.row for s in ours.layout.sites)
        assert _scheduled_sites(their_rows) == our_sites
    else:
        mirrored = [n_modes - 2 - row for row in their_rows]
        assert Counter(mirrored) == Counter(s.row for s in ours.layout.sites)
        assert _scheduled_sites(mirrored) == our_sites
