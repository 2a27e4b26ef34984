# Everything one section's loop was configured with, published once per
# change on /mesh/<section_id>/config (reliable, transient local), so a bag
# holds what a replay needs.

std_msgs/Header header
string section_id
string heater_id

# Chip the section belongs to: "paper" or "mesh", its size and topology.
string chip
uint32 n_modes
string topology

# Target power ratio and slope sign.
float64 target_pr
int8 slope

# Control law ("integral" or "sine") and its gains: integral_gain in W/s per
# unit PR error; sine gains dimensionless fractions per sample.
string law
float64 integral_gain
float64 sine_gain
float64 locked_sine_gain

# Lock detection.
float64 tolerance
uint32 lock_samples
uint32 lock_average

# Nominal heater data: power per 2 pi (W), range (W), resistance (ohm).
float64 power_per_2pi_w
float64 p_max_w
float64 heater_resistance_ohm

# Detectors the loop reads: PR = sensor / (total[0] + total[1]); amplitude
# from amplitude_detectors (upstream inputs for phi, own B2/C1/C2 for theta).
string sensor_detector
string[] total_detectors
string[] amplitude_detectors

# Topics the loop subscribes to.
string[] input_topics
