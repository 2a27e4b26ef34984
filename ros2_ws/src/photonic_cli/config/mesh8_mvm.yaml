# A seeded 8 x 8 Haar unitary programmed through the orchestrator on a 8 x 8
# Clements chip with the paper noise profile, then random input vectors.
# The mesh is brought up first (each MZI's couplers, arms and detector gains
# from heater sweeps read by its own detectors) and the target planned for
# the measured mesh; the program locks one column at a time, each on its own
# input vector. The output screen's loops set the relative output phases
# against the receivers' calibration with the screen off (see README, the
# orchestrator). About 35 minutes on 2 cores, most of it the bring-up.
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
  characterise: {passes: 3, points: 25, samples: 4}
  timeout_s: 3600         # each stage; the bring-up alone takes ~18 min on 2 quiet cores
  parameters:
    run_name: mesh8_mvm
    acquisition: columns
    lock_timeout_s: 1800.0
    service_timeout_s: 120.0
