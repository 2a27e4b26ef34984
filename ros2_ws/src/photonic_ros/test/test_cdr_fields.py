"""Fields read straight from the CDR bytes of the graph's per-sample messages."""

import struct

from hypothesis import given, settings, strategies as st
from photonic_interfaces.msg import GroundTruth, HeaterCommand, Photocurrents
from photonic_ros.cdr_fields import header_sample, heater_command_fields
from rclpy.serialization import serialize_message

ids = st.text(alphabet=st.characters(codec='utf-8', exclude_characters='\x00'), max_size=24)


@settings(max_examples=60, deadline=None)
@given(sample=st.integers(0, 2 ** 64 - 1), frame=st.text(max_size=20),
       kind=st.sampled_from([Photocurrents, HeaterCommand, GroundTruth]))
def test_the_sample_is_read_from_the_cdr_bytes_whatever_the_frame_id(sample, frame, kind):
    message = kind(sample=sample)
    message.header.frame_id = frame
    assert header_sample(serialize_message(message)) == sample


@settings(max_examples=100, deadline=None)
@given(sample=st.integers(0, 2 ** 64 - 1), frame=ids, section=ids, heater=ids,
       voltage=st.floats(allow_nan=False), power=st.floats(allow_nan=False),
       active=st.booleans())
def test_a_heater_command_s_sample_and_voltage_whatever_its_strings(
        sample, frame, section, heater, voltage, power, active):
    message = HeaterCommand(sample=sample, section_id=section, heater_id=heater,
                            voltage_v=voltage, power_w=power, active=active)
    message.header.frame_id = frame
    assert heater_command_fields(serialize_message(message)) == (sample, voltage)


def test_big_endian_cdr_is_read_too():
    def string(text, offset):   # (bytes, new offset): aligned length, text, NUL
        pad = -offset % 4
        data = bytes(pad) + struct.pack('>I', len(text) + 1) + text + b'\x00'
        return data, offset + len(data)
    body, offset = struct.pack('>iI', 1, 2), 8
    part, offset = string(b'f', offset)
    body += part + bytes(-offset % 8) + struct.pack('>Q', 77)
    offset += -offset % 8 + 8
    for text in (b'mzi_c0_r0_phi', b'h'):
        part, offset = string(text, offset)
        body += part
    body += bytes(-offset % 8) + struct.pack('>dd?', 2.5, 0.1, True)
    assert heater_command_fields(b'\x00\x00\x00\x00' + body) == (77, 2.5)


def test_not_plain_cdr_or_cut_short_gives_none():
    assert header_sample(b'\x00\x02\x00\x00' + bytes(20)) is None
    assert header_sample(b'\x00\x01') is None
    whole = serialize_message(HeaterCommand(sample=3, section_id='s', voltage_v=1.0))
    assert heater_command_fields(whole[:-12]) is None
    assert heater_command_fields(b'\x00\x07\x00\x00' + whole[4:]) is None   # XCDR2
