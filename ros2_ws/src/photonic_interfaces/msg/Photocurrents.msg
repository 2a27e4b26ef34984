# One synchronous reading of a set of transparent photodetectors.
# Published by photonic_chip_node on /chip/photocurrents.

# header.stamp: time the sample was taken (sim time in lockstep mode).
# header.frame_id: unused (empty).
std_msgs/Header header

# Lockstep sample counter, starts at 0 and increases by 1 per chip step.
uint64 sample

# Detector ids, e.g. "mzi_c0_r0_b2", "mzi_c0_r0_c1"; same length as currents_a.
string[] detector_ids

# Photocurrent of each detector, in amperes (A), dark current included
# (controllers subtract the dark current they measured with the laser off).
float64[] currents_a
