# What really happens on the simulated chip, on /chip/ground_truth.
# FOR EVALUATION ONLY: controllers and the orchestrator's control never read it.

std_msgs/Header header
uint64 sample

# Actual phase (rad, including the unknown offset, crosstalk and drift) and
# power (W) of every heater.
string[] heater_ids
float64[] heater_phases_rad
float64[] heater_powers_w

# The matrix the mesh implements now (couplers' errors included), row-major,
# n_modes x n_modes, real and imaginary parts.
uint32 n_modes
float64[] unitary_real
float64[] unitary_imag

# Fields entering and leaving the mesh (sqrt(W)), real and imaginary parts.
float64[] input_fields_real
float64[] input_fields_imag
float64[] output_fields_real
float64[] output_fields_imag
