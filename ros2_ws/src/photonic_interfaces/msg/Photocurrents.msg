# One synchronous reading of a group of transparent photodetectors.
# Published by photonic_chip_node on /chip/<group>/photocurrents, one topic
# per group: "inputs" (N x N chips), "gen_r0" (the paper's A1/A2) and one per
# MZI, e.g. "mzi_c0_r0" with its B2, C1 and C2 detectors.

# header.stamp: time the sample was taken (sim time in lockstep mode).
std_msgs/Header header

# Lockstep sample counter, starts at 0 and increases by 1 per chip step.
uint64 sample

# False while the laser is off: the currents are then dark currents, which
# controllers average and subtract from later readings.
bool laser_on

# Detector ids, e.g. "mzi_c0_r0_b2", "mzi_c0_r0_c1"; same length as currents_a.
string[] detector_ids

# Photocurrent of each detector, in amperes (A), dark current included.
float64[] currents_a
