"""The orchestrator node's parameters: one table, from which the node declares them.

Each row is (name, default, ``ParameterDescriptor``); rclpy enforces the
descriptors' ranges and read-only flags, so nothing checks them twice.
"""

from __future__ import annotations

from typing import Any

from photonic_ros.params import descriptor


def parameter_table() -> list[tuple[str, Any, Any]]:
    """Every parameter of the orchestrator: (name, default, descriptor)."""
    return [
        ('chip', 'paper', descriptor(
            "Chip kind, as the chip node's 'chip' parameter.", read_only=True,
            constraints='paper or mesh')),
        ('n_modes', 2, descriptor('Modes of the chip.', read_only=True, int_range=(2, 64))),
        ('topology', 'clements', descriptor('Mesh topology of the chip.', read_only=True,
                                            constraints='clements or reck')),
        ('seed', 0, descriptor('Seed of the calibration-vector chooser.',
                               int_range=(0, 2 ** 31 - 1))),
        ('lock_timeout_s', 120.0, descriptor(
            'Wall-clock limit (s) for the mesh to lock and for every wait on chip samples; '
            'goals may ask for less.',
            float_range=(0.1, 3600.0))),
        ('service_timeout_s', 10.0, descriptor(
            'Wall-clock limit for one service call of the graph (s).',
            float_range=(0.1, 600.0))),
        ('settle_samples', 20, descriptor(
            'Samples waited after an input change before readings are averaged (the paper '
            "chip's psi loop; a mesh chip's modulators need none).",
            int_range=(0, 100000))),
        ('average_samples', 100, descriptor('Samples averaged per product reading.',
                                            int_range=(1, 100000))),
        ('calibration_samples', 200, descriptor(
            'Samples averaged to calibrate the receivers.', int_range=(1, 100000))),
        ('dark_samples', 16, descriptor(
            'Laser-off samples the orchestrator needs for its dark currents; it turns '
            'the laser off for them if the chip start did not give enough.',
            int_range=(1, 100000))),
        ('record', True, descriptor('Record every topic of the graph to a new bag.',
                                    read_only=True)),
        ('bag_dir', 'bags', descriptor('Folder the bags go to (relative to the working '
                                       'directory).', read_only=True)),
        ('run_name', 'run', descriptor('What the run is; part of the bag name.',
                                       read_only=True)),
        ('detector_linear_max_w', 1e-3, descriptor(
            "Datasheet top of the transparent detectors' linear range (W, paper Fig. 3b): "
            "on mesh chips a program sets the chip's laser so the plan's brightest waveguide "
            'reaches it, for the best signal in the linear range; 0 leaves the laser alone.',
            float_range=(0.0, 1.0))),
        ('max_laser_power_w', 10e-3, descriptor(
            'Most light the laser may put into the chip (W), as the chip allows.',
            float_range=(1e-6, 1.0))),
        ('characterisation', False, descriptor(
            'Keep every transparent detector of each sample so the characterise service can '
            'run (without it, only the outputs and the receivers).', read_only=True)),
        ('acquisition', 'global', descriptor(
            "How a program locks a mesh chip: 'global', every loop at once on one "
            "calibration vector (the paper); 'columns', one column at a time, each on its "
            'own vector (photonic_mesh.acquisition), then the mesh held on the calibration '
            'vector; every relock goes the same way.', read_only=True,
            constraints='global or columns')),
        ('passive_model_file', '', descriptor(
            'JSON file of a bring-up: read at start (programs plan for it) and written by '
            'each characterise; empty: neither.', read_only=True)),
        ('power_per_2pi_w', 50e-3, descriptor(
            "Heaters' nominal power per 2 pi phase (W, datasheet) for the bring-up sweeps.",
            float_range=(1e-6, 10.0))),
        ('heater_p_max_w', 0.2, descriptor(
            "Heaters' nominal power range (W, datasheet); the sweeps stay inside it.",
            float_range=(1e-6, 100.0))),
        ('verify_probes', 0, descriptor(
            'Probe vectors of the verify step at the end of program (0: max(3 N, 24)).',
            int_range=(0, 100000))),
        ('fitted_receivers', True, descriptor(
            'After the verify step of program, read the receivers through the constants the '
            "probes fitted (photonic_mesh.verify.ReceiverFit: the diodes' imbalance and the "
            "hybrid's quadrature error taken out) instead of Eq. 4's atan2, the offsets read "
            'again the same way; until the next program.')),
        ('refine_passes', 1, descriptor(
            'Refinement passes after the verify step of program: each fits the phases the mesh '
            'really has to the matrix measured and moves every target so the loops bring it to '
            'the planned phases (photonic_mesh.correction.offset_targets), re-locks and '
            'verifies again on new probes, and keeps it only if the fidelity measured rose; '
            '0: none (each pass costs a lock, the screen rounds and a verify).',
            int_range=(0, 10))),
        ('refine_below', 0.99999, descriptor(
            'Refinement passes run only while the fidelity measured (output phases free) is '
            'below this: closer to 1 than the verify step resolves, a pass has nothing to gain '
            'and costs its lock and verify; 1.0: always.', float_range=(0.0, 1.0))),
        ('verify_samples', 20, descriptor('Samples averaged per verify probe.',
                                          int_range=(1, 100000))),
        ('relock_period_s', 10.0, descriptor(
            'Chip time (s) after which a product first re-locks the mesh (as it was '
            'acquired) and the screen; 0 never re-locks.', float_range=(0.0, 1e6))),
    ]
