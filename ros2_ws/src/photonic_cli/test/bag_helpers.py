"""Bags and child processes the ``photonic bag`` tests share (no tests here)."""

import argparse
import hashlib
from pathlib import Path
import subprocess
import sys
import threading

from builtin_interfaces.msg import Time
from mcap.writer import Writer as McapWriter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader

from photonic_cli import bag_tools
from photonic_interfaces.msg import HeaterCommand, Photocurrents
from photonic_ros.bag import BagWriter

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
PHOTOCURRENTS = 'photonic_interfaces/msg/Photocurrents'
HEATER_COMMAND = 'photonic_interfaces/msg/HeaterCommand'
BEST_EFFORT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)


def photocurrents(sample):
    message = Photocurrents(sample=sample, laser_on=sample >= 2,
                            currents_a=[1e-9 * sample, 2e-9 + 1e-12 * sample])
    message.header.stamp = Time(sec=0, nanosec=sample * MS)
    return message


def heater_command(sample, section='fake_a'):
    message = HeaterCommand(sample=sample, section_id=section, heater_id=section,
                            voltage_v=0.5 + 0.01 * sample, power_w=1e-3, active=True)
    message.header.stamp = Time(sec=0, nanosec=sample * MS)
    return message


def write_bag(directory, topics, messages):
    """Write ``messages`` [(topic, log_ns, message)] with ``topics`` {topic: (type, qos)}."""
    with BagWriter(directory) as writer:
        for topic, (type_name, profile) in topics.items():
            writer.add_topic(topic, type_name, profile)
        for topic, log_ns, message in messages:
            writer.write(topic, message, log_ns)
    return directory


def rosbags_counts(directory):
    with AnyReader([Path(directory)]) as reader:
        return {conn.topic: conn.msgcount for conn in reader.connections}


def snapshot(root):
    """Names, sizes, mtimes and hashes of every file under ``root``."""
    root = Path(root)
    paths = [root] if root.is_file() else sorted(root.rglob('*'))
    return {str(path): (path.stat().st_size, path.stat().st_mtime_ns,
                        hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else '')
            for path in paths}


def parse(argv):
    parser = argparse.ArgumentParser(prog='photonic')
    bag_tools.add_parser(parser.add_subparsers(dest='command', required=True))
    return parser.parse_args(['bag', *argv])


class Background:
    """Run ``function`` in a thread; keep its result or exception."""

    def __init__(self, function, *args):
        self.result = self.error = None
        self.stop = threading.Event()

        def body():
            try:
                self.result = function(*args, self.stop)
            except BaseException as error:  # handed to the test
                self.error = error
        self.thread = threading.Thread(target=body, daemon=True)
        self.thread.start()

    @property
    def done(self):
        return not self.thread.is_alive()

    def join(self, timeout_s=20.0):
        self.stop.set()
        self.thread.join(timeout_s)
        assert not self.thread.is_alive(), 'the player did not stop'


def child(argv):
    """Start ``photonic bag ARGV`` in a child process (the tool as a user runs it)."""
    code = f'import sys\nfrom photonic_cli.bag_tools import main\nsys.exit(main({argv!r}))\n'
    return subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def end_child(process, signum, timeout_s=20.0):
    """Send ``signum``, wait for the exit; kill on a timeout. Return (code, out, err)."""
    try:
        if process.poll() is None:
            process.send_signal(signum)
        out, err = process.communicate(timeout=timeout_s)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate(timeout=10.0)
    return process.returncode, out, err


def foreign_mcap(path, schema_encoding, message_encoding, schema_name='Thing',
                 schema_data=b'{}', schemaless=False):
    with open(path, 'wb') as stream:
        writer = McapWriter(stream)
        writer.start(profile='', library='test')
        schema_id = 0 if schemaless else writer.register_schema(
            name=schema_name, encoding=schema_encoding, data=schema_data)
        channel_id = writer.register_channel(topic='/foreign', message_encoding=message_encoding,
                                             schema_id=schema_id)
        writer.add_message(channel_id, log_time=T0, data=b'\x00\x01\x00\x00\x07\x00\x00\x00',
                           publish_time=T0)
        writer.finish()
    return path
