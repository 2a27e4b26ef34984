"""
Per-section feedback controller node (section_controller_node).

One lifecycle node per actuator-coupler-sensor section: active closes
the loop, inactive holds the last heater command. The control law lives
in the pure ``photonic_mesh`` library.
"""
