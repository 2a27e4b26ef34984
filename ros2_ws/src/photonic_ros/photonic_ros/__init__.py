"""Thin ROS glue shared by the project's nodes (the physics lives in photonic_mesh)."""
