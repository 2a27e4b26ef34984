# Example parameters of photonic_chip_node's node `chip` (keyed by its name).
# ros2 run photonic_chip_node chip_node --ros-args --params-file config/chip.yaml
# Units are SI. Floats must be written as floats (1000.0, not 1000).
/chip:
  ros__parameters:
    # Structure and physics (read-only).
    chip: mesh                # 'paper' (psi generator, one gate, a receiver) or 'mesh'
    n_modes: 4                # N of an N x N mesh, 2..64 (ignored for 'paper')
    topology: clements        # clements (rectangular) or reck (triangular)
    seed: 0                   # chip RNG seed: same seed, same lockstep run
    noise_profile: paper      # ideal or paper (photonic_mesh.profiles)
    sample_rate_hz: 1000.0    # one step lasts 1 / sample_rate_hz, 1..100000 Hz
    clock_mode: lockstep      # lockstep (publishes /clock, waits for answers) or realtime
    dark_samples: 32          # first samples with the laser off (dark-current measurement)
    initial_voltage_v: 0.0    # heater voltage before the first command, V
    # Lockstep (may change at run time).
    lockstep_timeout_s: 1.0   # wall time to wait for a sample's answers before stepping anyway
    hold_after_silence_s: 3.0 # stop waiting for a section not heard from for this long
    startup_timeout_s: 30.0   # wall time to wait for every expected section before sample 0
    expected_sections: ['*']  # '*' = every section; or ids such as mzi_c0_r0_phi
    max_samples: 0            # stop after this many samples; 0 runs forever
    truth_every: 10           # /chip/ground_truth every n samples and the last (1: every one)
