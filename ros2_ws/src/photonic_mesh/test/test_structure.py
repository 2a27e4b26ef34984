"""Detector groups: every section reads one Photocurrents message a sample (and the receivers)."""

import pytest

from photonic_mesh.structure import detector_group, make_structure

CHIPS = [('paper', 2, 'clements'), ('mesh', 4, 'clements'), ('mesh', 8, 'clements'),
         ('mesh', 5, 'reck')]


@pytest.mark.parametrize('kind, n, topology', CHIPS)
def test_each_section_reads_one_group_which_carries_all_it_needs(kind, n, topology):
    structure = make_structure(kind, n, topology)
    reading = structure.reading_groups()
    home = structure.detector_groups()
    assert set(reading) == set(home)
    for group, indices in home.items():       # a group's own detectors come first
        assert reading[group][:len(indices)] == indices
        assert len(set(reading[group])) == len(reading[group])
    for wiring in structure.all_sections:
        groups = structure.section_groups(wiring)
        assert len([g for g in groups if g != 'receivers']) == 1, wiring.section_id
        taken = [i for indices in groups.values() for i in indices]
        needed = {wiring.sensor, *wiring.total, *wiring.amplitude_detectors}
        assert sorted(taken) == sorted(needed)
        for group, indices in groups.items():
            assert set(indices) <= set(reading[group])
            if group == 'receivers':
                assert all(detector_group(structure.detector_ids[i]) == 'receivers'
                           for i in indices)


def test_a_phi_sections_mzi_group_carries_the_detectors_upstream():
    structure = make_structure('mesh', 4, 'clements')
    ids = structure.detector_ids
    carried = [ids[i] for i in structure.reading_groups()['mzi_c1_r1']]
    assert carried == ['mzi_c1_r1_b2', 'mzi_c1_r1_c1', 'mzi_c1_r1_c2', 'mzi_c0_r0_c2',
                       'mzi_c0_r2_c1']
    # A group carries a constant number of extras, whatever the mesh size.
    big = make_structure('mesh', 16, 'clements')
    assert max(len(v) for k, v in big.reading_groups().items()
               if k.startswith('mzi_')) <= 6
