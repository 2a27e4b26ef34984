# A voltage command for one heater, sent by the section controller that owns it.

# header.stamp: time of the sample this command answers (sim time in lockstep).
std_msgs/Header header

# The lockstep sample this command answers (Photocurrents.sample).
uint64 sample

# Section that sent the command, e.g. "mzi_c2_r1_theta".
string section_id

# Heater the command drives, e.g. "mzi_c2_r1_theta" or "psi".
string heater_id

# Heater drive voltage, in volts (V). The heater power is V^2 / R.
float64 voltage_v
