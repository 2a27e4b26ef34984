"""rosbag2 bags on the wheel route: a writer and crash recovery (the node is in recorder.py).

A bag is a rosbag2 directory as ROS 2 Jazzy writes it (DESIGN.md): the data
file ``<dirname>_0.mcap`` (profile ``ros2``, schemas ``ros2msg``, messages
``cdr``) and ``metadata.yaml`` (rosbag2 metadata version 9), so that
``ros2 bag``, Foxglove and the ``rosbags`` library open it as it is.

This package's names are its API; the modules behind them are ``schema``
(``ros2msg`` schema texts), ``cdr`` (encoding rclpy messages), ``metadata``
(QoS and ``metadata.yaml`` YAML), ``writer`` (``BagWriter``), ``reader``
(files, also unfinished ones) and ``recovery`` (``recover``).
"""

from .errors import BagError
from .metadata import METADATA_FILE, METADATA_VERSION, qos_yaml, ROS_DISTRO
from .reader import MCAP_MAGIC, read_counts
from .recovery import recover, RecoveryReport
from .schema import full_type_name, message_class, SCHEMA_SEPARATOR, schema_text
from .writer import BagWriter, DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_PERIOD_S

__all__ = [
    'BagError', 'BagWriter', 'DEFAULT_CHUNK_SIZE', 'DEFAULT_FLUSH_PERIOD_S', 'full_type_name',
    'MCAP_MAGIC', 'message_class', 'METADATA_FILE', 'METADATA_VERSION', 'qos_yaml',
    'read_counts', 'recover', 'RecoveryReport', 'ROS_DISTRO', 'SCHEMA_SEPARATOR', 'schema_text',
]
