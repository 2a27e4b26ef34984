# A mesh's passive optics as the characterisation measured them
# (photonic_mesh.correction.PassiveModel), per MZI in site order.
std_msgs/Header header
string[] site_ids
# Coupler splitting errors (rad): first and second coupler of each site (2 per site).
float64[] coupler_errors_rad
# Field transmissions (4 per site): upper and lower input arm, upper and lower
# internal arm (relative: the model folds each MZI's loss into its input arms).
float64[] arm_transmission
# Detector gains relative to C1 (3 per site): B2, C1, C2.
float64[] detector_gain
# The chip samples the measurement spans (0, 0: read from passive_model_file).
uint64 first_sample
uint64 last_sample
