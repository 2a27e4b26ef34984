"""Detector ids and groups: the order of the chip's photocurrents and what names them."""

import pytest

from photonic_mesh.structure import detector_group, make_structure

CHIPS = [('paper', 2, 'clements'), ('mesh', 4, 'clements'), ('mesh', 8, 'clements'),
         ('mesh', 5, 'reck')]


@pytest.mark.parametrize('kind, n, topology', CHIPS)
def test_the_groups_split_the_detectors_in_order_and_the_receivers_come_last(kind, n, topology):
    structure = make_structure(kind, n, topology)
    ids = structure.detector_ids
    assert len(set(ids)) == len(ids)
    groups = structure.detector_groups()
    assert sorted(i for indices in groups.values() for i in indices) == list(range(len(ids)))
    for group, indices in groups.items():
        assert list(indices) == sorted(indices)
        assert all(detector_group(ids[i]) == group for i in indices)
    receivers = groups.get('receivers', ())
    assert list(receivers) == list(range(structure.n_transparent, len(ids)))


@pytest.mark.parametrize('kind, n, topology', CHIPS)
def test_every_section_reads_detectors_of_the_chip(kind, n, topology):
    structure = make_structure(kind, n, topology)
    for wiring in structure.all_sections:
        needed = [wiring.sensor, *wiring.total, *wiring.amplitude_detectors]
        assert all(0 <= i < len(structure.detector_ids) for i in needed), wiring.section_id


def test_the_reading_indices_name_the_outputs_and_each_receivers_four_diodes():
    structure = make_structure('mesh', 4, 'clements')
    ids = structure.detector_ids
    outputs, receivers = structure.reading_indices()
    assert [ids[i] for i in outputs] == list(structure.output_detectors)
    assert receivers.shape == (len(structure.receiver_ids), 4)
    assert [ids[i] for i in receivers[0]] == [f'{structure.receiver_ids[0]}_{d}'
                                              for d in ('gp', 'gm', 'hp', 'hm')]
