"""Sample messages and independent readers the bag tests share (no tests here)."""

import array
from pathlib import Path
import warnings

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rosbags.highlevel import AnyReader
import yaml

from photonic_interfaces.msg import HeaterCommand, Photocurrents

with warnings.catch_warnings():
    # mcap_ros2.reader warns about itself at import (its module docstring).
    warnings.simplefilter('ignore', DeprecationWarning)
    from mcap_ros2.reader import read_ros2_messages

PHOTOCURRENTS = 'photonic_interfaces/msg/Photocurrents'
DETECTORS = ['mzi_c0_r0_b2', 'mzi_c0_r0_c1', 'mzi_c0_r0_c2']


def photocurrents(sample, detectors=DETECTORS):
    message = Photocurrents(sample=sample, laser_on=bool(detectors),
                            currents_a=[1e-9 * (sample + k) for k in range(len(detectors))])
    message.header.stamp.sec, message.header.stamp.nanosec = sample // 10, 7 + sample
    message.header.frame_id = 'chip'
    return message


def heater_command(sample):
    message = HeaterCommand(sample=sample, section_id='mzi_c0_r0_theta',
                            heater_id='mzi_c0_r0_theta', voltage_v=1.5 + sample,
                            power_w=4.5e-3, active=sample % 2 == 0)
    message.header.stamp.sec = sample
    return message


def diagnostics(with_status):
    status = [DiagnosticStatus(level=DiagnosticStatus.WARN, name='chip', message='drift',
                               hardware_id='sim',
                               values=[KeyValue(key='k', value='v'), KeyValue()])]
    return DiagnosticArray(status=status if with_status else [])


def assert_same(original, decoded, path='message'):
    """Compare a decoded message with the rclpy original field by field."""
    if hasattr(original, 'get_fields_and_field_types'):
        for name in original.get_fields_and_field_types():
            assert_same(getattr(original, name), getattr(decoded, name), f'{path}.{name}')
    elif isinstance(original, bytes):  # an octet: readers give its integer value
        assert decoded in (original, original[0]), path
    elif isinstance(original, (list, tuple, array.array, np.ndarray)):
        decoded = list(decoded)
        assert len(decoded) == len(original), path
        for index, (want, got) in enumerate(zip(original, decoded)):
            assert_same(want, got, f'{path}[{index}]')
    else:
        assert decoded == original, f'{path}: {decoded!r} != {original!r}'


def rosbags_messages(directory):
    """Read (topic, log time, message) and per-topic counts with rosbags."""
    with AnyReader([Path(directory)]) as reader:
        counts = {conn.topic: conn.msgcount for conn in reader.connections}
        messages = [(conn.topic, timestamp, reader.deserialize(raw, conn.msgtype))
                    for conn, timestamp, raw in reader.messages()]
    return messages, counts


def mcap_messages(directory):
    """Read (topic, log time, publish time, message) with mcap_ros2."""
    (path,) = Path(directory).glob('*.mcap')
    return [(m.channel.topic, m.log_time_ns, m.publish_time_ns, m.ros_msg)
            for m in read_ros2_messages(str(path))]


def load_metadata(directory):
    text = (Path(directory) / 'metadata.yaml').read_text()
    return yaml.safe_load(text)['rosbag2_bagfile_information'], text


def topic_counts(metadata):
    return {entry['topic_metadata']['name']: entry['message_count']
            for entry in metadata['topics_with_message_count']}
