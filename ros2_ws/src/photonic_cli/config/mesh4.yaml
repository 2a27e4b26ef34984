# A 4x4 Clements mesh programmed to the seeded Haar unitary of seed 3: the
# targets and the chip's calibration input come from the core's chooser.
#   photonic up ros2_ws/src/photonic_cli/config/mesh4.yaml --until-locked 60
chip:
  chip: mesh
  n_modes: 4
  topology: clements
  seed: 3
  noise_profile: ideal
  clock_mode: lockstep
controllers:
  mode: hosted
  parameters: {law: sine}
program:
  unitary: haar
  seed: 3
