# What each of /chip/photocurrents' currents is: the chip's detector ids, in
# the order of the currents. Latched (transient local) on /chip/detectors by
# photonic_chip_node, so a late subscriber and every bag get it.

# Detector ids: transparent detectors first ("in_r0" or "gen_r0_a1",
# "mzi_c0_r0_b2", ...), then the coherent receivers' diodes ("rx_r0_gp", ...).
string[] detector_ids
