# State of one actuator-coupler-sensor section's feedback loop.
# Published by section_controller_node on /mesh/<section_id>/state.

# header.stamp: time of the sample this state refers to.
std_msgs/Header header

# Section id, e.g. "mzi_c2_r1_theta" (0-based column c and row r).
string section_id

# Target power ratio PR = P(sensor) / P_T, dimensionless, in [0, 1].
float64 target_pr

# Slope sign of dPR/d(heater power) the loop locks on: +1 or -1.
int8 slope

# Measured power ratio, dimensionless, in [0, 1].
float64 measured_pr

# Control error measured_pr - target_pr, dimensionless.
float64 error

# True when |error| < tolerance has held for the configured number of samples.
bool locked

# True when the loop is closed (lifecycle state active); false while holding.
bool active

# Heater power in force, in watts (W).
float64 heater_power_w

# Heater voltage in force, in volts (V).
float64 heater_voltage_v
