"""
Simulated photonic integrated circuit node (photonic_chip_node).

Publishes photocurrents and receiver readings under ``/chip/...`` and
applies the heater commands it receives. The physics lives in the pure
``photonic_mesh`` library; this package only wraps it in a ROS 2 node.
"""
