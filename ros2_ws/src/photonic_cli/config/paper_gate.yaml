# The paper's 3-stage chip (Fig. 4) with the gate programmed to
# phi = 1.8 pi, theta = 0.15 pi (paper Eq. 6): the psi loop makes the
# calibration input [1, 1]/sqrt(2), the gate's loops lock PR(B) = 0.2061 and
# PR(C) = 0.6836, both on the positive slope.
#   photonic up ros2_ws/src/photonic_cli/config/paper_gate.yaml --until-locked 60
chip:
  chip: paper
  seed: 1
  noise_profile: paper
  # Optional: change the profile's parameters by name (photonic_mesh.profiles);
  # the controllers get the heater figures as their nominal lag model.
  # profile_overrides: {heater_time_constant_s: 1.0e-3, command_latency_samples: 1}
  sample_rate_hz: 1000.0
  clock_mode: lockstep
controllers:
  mode: hosted
  parameters:
    law: sine
    lock_average: 10
    state_every: 1   # three sections: a state per sample costs nothing (Fig. 6 from the bag)
  sections:
    gen_r0_psi: {target_pr: 0.5, slope: 1}
    mzi_c0_r0_phi: {target_pr: 0.2061, slope: 1}
    mzi_c0_r0_theta: {target_pr: 0.6836, slope: 1}
