# Coherent-receiver readings of one sample, published on /chip/receivers.
# Receiver rx_r<m> sits between outputs m and m+1 and taps a small fraction of
# their light; chi = atan2(g_plus - g_minus, h_plus - h_minus) (paper Eq. 4)
# after the calibration of Supplement 1.

std_msgs/Header header
uint64 sample
bool laser_on

# Receiver ids, e.g. "rx_r0"; every array below has this length.
string[] receiver_ids

# Photocurrents of the four diodes of each receiver, in amperes (A).
float64[] g_plus_a
float64[] g_minus_a
float64[] h_plus_a
float64[] h_minus_a
