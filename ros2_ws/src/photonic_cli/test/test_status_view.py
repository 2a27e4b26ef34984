"""``photonic status``'s rendering, on states made here (no ROS)."""

from types import SimpleNamespace

from rich.console import Console

from photonic_cli.status import (chip_line, condition, grid, grid_width, place, snapshot_line,
                                 sort_sections, view)


def state(section_id, error=0.0, locked=True, saturated=False, lifecycle='active'):
    return SimpleNamespace(section_id=section_id, lifecycle_state=lifecycle, target_pr=0.5,
                           measured_pr=0.5 + error, error=error, slope=-1, locked=locked,
                           saturated=saturated, heater_voltage_v=3.25, loop_period_s=1e-3,
                           sample=42)


def render(renderable, width=120):
    console = Console(width=width, record=True, color_system=None)
    console.print(renderable)
    return console.export_text()


MESH4 = ['mzi_c0_r0_phi', 'mzi_c0_r0_theta', 'mzi_c0_r2_phi', 'mzi_c0_r2_theta',
         'mzi_c1_r1_phi', 'mzi_c1_r1_theta', 'out_r1_delta', 'gen_r0_psi']


def test_sections_are_placed_by_column_then_row():
    assert place('mzi_c12_r3_theta').column == 'c12' and place('mzi_c12_r3_theta').row == 3
    assert place('gen_r0_psi').column == 'gen'
    assert place('out_r2_delta').column == 'out'
    assert place('odd-name').column == 'odd-name'     # any other id still has a place
    order = sort_sections(['out_r1_delta', 'mzi_c1_r1_phi', 'mzi_c0_r2_theta', 'gen_r0_psi',
                           'mzi_c0_r0_phi', 'mzi_c10_r1_phi', 'mzi_c2_r1_phi'])
    assert order == ['gen_r0_psi', 'mzi_c0_r0_phi', 'mzi_c0_r2_theta', 'mzi_c1_r1_phi',
                     'mzi_c2_r1_phi', 'mzi_c10_r1_phi', 'out_r1_delta']


def test_a_snapshot_line_starts_with_the_id_and_holds_every_field():
    line = snapshot_line('mzi_c0_r0_phi', state('mzi_c0_r0_phi', error=2.5e-3, locked=False))
    fields = dict(word.split('=') for word in line.split()[1:])
    assert line.split()[0] == 'mzi_c0_r0_phi'
    assert fields == {'lifecycle': 'active', 'target': '0.500000', 'measured': '0.502500',
                      'error': '+2.500e-03', 'slope': '-1', 'heater_v': '3.2500',
                      'lock': 'no', 'period_ms': '1.000', 'sample': '42'}
    assert snapshot_line('mzi_c0_r0_phi', None) == 'mzi_c0_r0_phi state=missing'


def test_the_state_word_orders_missing_silent_holding_before_the_lock():
    assert condition(None) == 'missing'
    assert condition(state('a'), age_s=5.0) == 'silent'
    assert condition(state('a', lifecycle='inactive')) == 'holding'
    assert condition(state('a', locked=False)) == 'locking'
    assert condition(state('a', locked=False, saturated=True)) == 'extremum'
    assert condition(state('a')) == 'locked'


def test_the_chip_line_reads_the_diagnostic_values():
    kv = [SimpleNamespace(key=k, value=v) for k, v in (
        ('sample', '1906'), ('achieved samples/s', '37.0'), ('sample rate (Hz)', '1000'),
        ('clock mode', 'lockstep'), ('lockstep timeouts', '2'))]
    line = chip_line(SimpleNamespace(message='running; 2 lockstep timeouts', values=kv))
    assert line == ('chip: running; 2 lockstep timeouts | sample 1906 | 37.0 samples/s (rate '
                    '1000 Hz, lockstep) | lockstep timeouts 2')
    assert chip_line(None) == 'chip: no /diagnostics yet (the graph has no chip publishing them)'
    assert chip_line(None, True, 30.0) == ('chip: no /diagnostics in 30 s, though the chip '
                                           'publishes them')


def test_the_grid_is_laid_out_like_the_mesh():
    states = {s: state(s) for s in MESH4 if s != 'mzi_c1_r1_theta'}
    states['mzi_c0_r2_phi'] = state('mzi_c0_r2_phi', error=-3e-2, locked=False)
    lines = render(grid(states, MESH4, {})).splitlines()
    assert lines[0].split() == ['gen', 'c0', 'c1', 'out']
    rows = {line.split()[0]: line for line in lines[1:]}
    assert set(rows) == {'r0', 'r1', 'r2'}
    assert 'ψ+0e+00' in rows['r0'] and 'θ+0e+00 φ+0e+00' in rows['r0']
    assert 'φ-3e-02' in rows['r2']
    assert 'θ  ---' in rows['r1'] and 'δ+0e+00' in rows['r1']     # no state yet
    marks = render(grid(states, MESH4, {}, values=False)).splitlines()
    assert marks[1].split() == ['r0', 'ψ', 'θφ']


def test_the_view_lists_what_is_not_locked_and_hides_values_when_narrow():
    states = {s: state(s) for s in MESH4}
    states['mzi_c1_r1_theta'] = state('mzi_c1_r1_theta', error=0.2, locked=False)
    states['mzi_c0_r0_phi'] = state('mzi_c0_r0_phi', lifecycle='inactive')
    text = render(view(states, MESH4, {}, None, width=120), width=120)
    assert '8 sections: 6 locked, 1 locking, 1 holding' in text
    assert '2 not locked' in text
    # Largest error first in the list.
    assert text.index('mzi_c1_r1_theta') < text.index('mzi_c0_r0_phi')
    assert grid_width(MESH4) > 20
    narrow = render(view(states, MESH4, {}, None, width=20), width=60)
    assert 'θ+2e-01' not in narrow and 'θφ' in narrow
    everything = render(view({s: state(s) for s in MESH4}, MESH4, {}, None), width=120)
    assert 'not locked' not in everything
