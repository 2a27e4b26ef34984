# A seeded 8 x 8 Haar unitary programmed through the orchestrator on a 8 x 8
# Clements chip with the paper noise profile, then random input vectors.
# The output screen's loops set the relative output phases against the
# receivers' calibration with the screen off (see README, the orchestrator).
#   photonic mvm ros2_ws/src/photonic_cli/config/mesh8_mvm.yaml
chip:
  chip: mesh
  n_modes: 8
  topology: clements
  seed: 2
  noise_profile: paper
  clock_mode: lockstep
  wait_for_observers: 1   # the orchestrator's recorder: the bag starts at sample 0
controllers:
  mode: hosted
  parameters:
    law: sine
    lock_average: 10
orchestrator:
  target: haar
  seed: 4
  inputs: random
  n_inputs: 8
  parameters:
    run_name: mesh8_mvm
