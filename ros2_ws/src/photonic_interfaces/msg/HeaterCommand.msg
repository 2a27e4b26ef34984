# A voltage command for one heater, sent by the section controller that owns
# it on /mesh/<section_id>/heater_command, once per lockstep sample (inactive
# controllers answer with their held command).

# header.stamp: time of the sample this command answers (sim time in lockstep).
std_msgs/Header header

# The lockstep sample this command answers (Photocurrents.sample).
uint64 sample

# Section that sent the command, e.g. "mzi_c2_r1_theta".
string section_id

# Heater the command drives (its id equals the section id).
string heater_id

# Heater drive voltage, in volts (V): sqrt(power_w * nominal resistance).
float64 voltage_v

# The heater power the loop integrates, in watts (W).
float64 power_w

# True when the loop is closed, false while it holds its command.
bool active
