"""``photonic plot``: the figures from the golden bag and from reports made here."""

import json
from pathlib import Path

import numpy as np
import pytest

from photonic_cli.main import build_parser
from photonic_cli.plots import (column_figure, mvm_arrays, output_fields, read_traces,
                                SectionTrace, write_figures)
from photonic_cli.session import ToolError

GOLDEN = Path(__file__).resolve().parents[4] / 'bags' / 'golden_paper2x2'
PNG = b'\x89PNG\r\n\x1a\n'


def report(n_products=4, n=3, seed=0):
    rng = np.random.default_rng(seed)
    products = []
    for _ in range(n_products):
        expected = rng.dirichlet(np.ones(n))
        chi = rng.uniform(-np.pi, np.pi, n - 1)
        products.append({
            'expected_power_ratios': expected.tolist(),
            'measured_power_ratios': (expected + 1e-3).tolist(),
            'expected_relative_phases': chi.tolist(),
            'measured_relative_phases': (chi + 0.02).tolist(),
            'power_errors': [1e-3] * n, 'phase_errors': [0.02] * (n - 1)})
    return {'products': products}


def run(*argv):
    args = build_parser().parse_args(['plot', *argv])
    return args.run(args)


def test_output_fields_follow_the_adjacent_relative_phases():
    # chi_0 = arg y_0 - arg y_1 and chi_1 = arg y_1 - arg y_2 (MatrixVectorProduct.srv).
    fields = output_fields(np.array([[0.25, 0.25, 0.5]]), np.array([[0.5, -0.25]]))
    np.testing.assert_allclose(np.abs(fields), [[0.5, 0.5, np.sqrt(0.5)]])
    np.testing.assert_allclose(np.angle(fields[0, :-1]) - np.angle(fields[0, 1:]),
                               [0.5, -0.25])
    assert np.angle(fields[0, 0]) == 0


def test_a_report_gives_the_mvm_figures(tmp_path):
    source = tmp_path / 'run.json'
    source.write_text(json.dumps(report()))
    assert run(str(source), '--out', str(tmp_path / 'figures')) == 0
    for name in ('mvm.png', 'mvm_complex.png'):
        assert (tmp_path / 'figures' / name).read_bytes()[:8] == PNG


@pytest.mark.ros
def test_the_golden_bag_gives_the_lock_figure(tmp_path):
    traces = read_traces(GOLDEN)
    assert set(traces) == {'gen_r0_psi', 'mzi_c0_r0_phi', 'mzi_c0_r0_theta'}
    gen = traces['gen_r0_psi']
    # The paper configs keep a state per sample (state_every: 1).
    assert np.array_equal(gen.sample, np.arange(gen.sample.size)) and gen.sample.size > 1000
    # The MZI's loops hold during the products: no closed-loop error is drawn there.
    mzi = traces['mzi_c0_r0_theta']
    assert mzi.active.any() and not mzi.active.all()
    assert np.isnan(mzi.closed_loop_error()[~mzi.active]).all()
    written = write_figures(GOLDEN, tmp_path)
    assert [p.name for p in written] == ['lock.png']     # one MZI column: no column figure
    assert written[0].read_bytes()[:8] == PNG


def test_a_mesh_gets_the_lock_by_column_figure():
    def trace(error):
        samples = np.arange(5)
        return SectionTrace(samples, np.full(5, 0.5), np.full(5, 0.5), np.asarray(error),
                            np.ones(5, dtype=bool))
    traces = {'mzi_c0_r0_theta': trace([1e-1, 1e-2, 1e-4, 1e-4, 1e-4]),
              'mzi_c1_r1_theta': trace([1e-1, 1e-1, 1e-2, 1e-4, 1e-4]),
              'out_r1_delta': trace([0.2] * 5)}
    figure = column_figure(traces, 'mesh')
    lines = figure.axes[0].get_lines()
    assert [line.get_label() for line in lines[:2]] == ['c0', 'c1']
    np.testing.assert_allclose(lines[1].get_ydata(), [1e-1, 1e-1, 1e-2, 1e-4, 1e-4])
    assert column_figure({'mzi_c0_r0_theta': traces['mzi_c0_r0_theta']}, 'one') is None


def test_bad_sources_say_what_is_wrong(tmp_path, capsys):
    assert run(str(tmp_path / 'missing.json')) == 2
    assert 'does not exist: give a bag' in capsys.readouterr().err
    empty = tmp_path / 'empty.json'
    empty.write_text('{"products": []}')
    assert run(str(empty)) == 1
    assert 'the report has no products' in capsys.readouterr().err
    broken = tmp_path / 'broken.json'
    broken.write_text('{"products": [{"power_errors": [0.1]}]}')
    assert run(str(broken)) == 1
    assert "products are not photonic mvm's" in capsys.readouterr().err
    not_json = tmp_path / 'text.json'
    not_json.write_text('not json')
    assert run(str(not_json)) == 1
    assert 'cannot read the report' in capsys.readouterr().err
    with pytest.raises(ToolError, match='no products'):
        mvm_arrays({})
