# State of one actuator-coupler-sensor section's feedback loop.
# Published by section_controller_node on /mesh/<section_id>/state.

# header.stamp: time of the sample this state refers to.
std_msgs/Header header

# The sample this state refers to.
uint64 sample

# Section id, e.g. "mzi_c2_r1_theta" (0-based column c and row r).
string section_id

# Lifecycle state label: "unconfigured", "inactive", "active", "finalized".
string lifecycle_state

# Target power ratio PR = P(sensor) / P_T, dimensionless, in [0, 1].
float64 target_pr

# Slope sign of dPR/d(heater power) the loop locks on: +1 or -1.
int8 slope

# Measured power ratio (dark current subtracted), dimensionless.
float64 measured_pr

# Control error measured_pr - target_pr, dimensionless.
float64 error

# Amplitude of the section's sinusoid, from the detectors it reads.
float64 amplitude

# True when the lock condition (mean error of lock_average samples within
# tolerance for lock_samples samples) holds.
bool locked

# True when the target is out of reach and the loop holds the nearest extremum.
bool saturated

# True when the loop is closed (lifecycle state active); false while holding.
bool active

# Heater power and voltage in force, in watts (W) and volts (V).
float64 heater_power_w
float64 heater_voltage_v

# Time between the last two samples (from their header stamps), in seconds (s).
float64 loop_period_s

# Samples answered since the node was configured: a heartbeat that tells a
# live, holding section from a dead one.
uint64 samples_answered
