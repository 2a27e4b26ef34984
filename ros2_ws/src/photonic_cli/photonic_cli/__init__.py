"""The photonic command-line tool (thin equivalents of ros2 launch and friends)."""
