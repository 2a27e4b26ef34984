"""``photonic bag check``: the per-sample topics of a bag, whole or not."""

from pathlib import Path

from photonic_cli.main import build_parser
from photonic_interfaces.msg import HeaterCommand
from photonic_ros.bag import BagWriter
from photonic_ros import qos
from rclpy.serialization import serialize_message

GOLDEN = Path(__file__).resolve().parents[4] / 'bags' / 'golden_paper2x2'


def check(capsys, bag):
    args = build_parser().parse_args(['bag', 'check', str(bag)])
    code = args.run(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_the_golden_bag_is_whole(capsys):
    code, out, err = check(capsys, GOLDEN)
    assert code == 0 and err == '', err
    rows = out.splitlines()
    assert rows[-1] == '0 messages missing on 6 per-sample topics'
    assert '/chip/ground_truth' in out and '/mesh/gen_r0_psi/heater_command' in out


def _bag(directory, samples):
    writer = BagWriter(directory)
    writer.add_topic('/mesh/a/heater_command', 'photonic_interfaces/msg/HeaterCommand',
                     [qos.LOCKSTEP_PUB])
    for sample in samples:
        data = serialize_message(HeaterCommand(sample=sample))
        writer.write_serialized('/mesh/a/heater_command', data, sample + 1, sample + 1)
    writer.close()


def test_a_gap_is_named_and_exits_1(capsys, tmp_path):
    _bag(tmp_path / 'gap', [0, 1, 2, 5, 6])
    code, out, err = check(capsys, tmp_path / 'gap')
    assert code == 1
    assert 'photonic bag check: /mesh/a/heater_command: 2 messages missing (samples 3..4)' in err
    assert out.splitlines()[-1] == '2 messages missing on 1 per-sample topics'


def test_counts_that_disagree_with_metadata_are_reported(capsys, tmp_path):
    _bag(tmp_path / 'meta', range(4))
    metadata = tmp_path / 'meta' / 'metadata.yaml'
    metadata.write_text(metadata.read_text().replace('message_count: 4', 'message_count: 9'))
    code, out, err = check(capsys, tmp_path / 'meta')
    assert code == 1 and 'says 9 messages on /mesh/a/heater_command' in err, err
    assert out.splitlines()[-1].endswith('1 disagreements with metadata.yaml')
