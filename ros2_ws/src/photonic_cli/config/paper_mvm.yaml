# The paper's matrix-vector-product experiment (Sec. 4.3, Fig. 8) through the
# graph: the 3-stage chip with the paper noise profile, the orchestrator
# programs the gate to phi = 1.8 pi, theta = 0.15 pi (PR(B) 0.2061, PR(C)
# 0.6836 with the psi loop making [1, 1]/sqrt(2)), calibrates the coherent
# receiver (Supplement 1), then runs the nine input vectors: PR(A) 20/40/60/80 %
# with chi_A = 0 and pi, and the calibration vector. Records a bag in bags/.
#   photonic mvm ros2_ws/src/photonic_cli/config/paper_mvm.yaml
chip:
  chip: paper
  seed: 1
  noise_profile: paper
  sample_rate_hz: 1000.0
  clock_mode: lockstep
  wait_for_observers: 1   # the orchestrator's recorder: the bag starts at sample 0
controllers:
  mode: hosted
  parameters:
    law: sine
    lock_average: 10
    state_every: 1   # three sections: a state per sample costs nothing (Fig. 6 from the bag)
orchestrator:
  target: paper_gate
  inputs: paper
  parameters:
    run_name: paper_mvm
