# One synchronous reading of every photodetector of the chip.
# Published by photonic_chip_node on /chip/photocurrents, one message per
# sample: the currents are in the order of the latched /chip/detectors
# (DetectorLayout), which names each detector, e.g. "mzi_c0_r0_b2",
# "gen_r0_a1", "rx_r0_gp". One topic for the whole chip, and no ids per
# sample: a 16x16 mesh's 255 sections each read this message every sample.

# header.stamp: time the sample was taken (sim time in lockstep mode).
std_msgs/Header header

# Lockstep sample counter, starts at 0 and increases by 1 per chip step.
uint64 sample

# False while the laser is off: the currents are then dark currents, which
# controllers average and subtract from later readings.
bool laser_on

# Photocurrent of each detector, in amperes (A), dark current included.
float64[] currents_a
