"""Pure physics and control library of the photonic mesh project.

Mach-Zehnder interferometer (MZI) transfer matrices, mesh decompositions,
calibration vectors and the per-section feedback law. This package never
imports rclpy: the ROS 2 nodes are thin wrappers around it.
"""
