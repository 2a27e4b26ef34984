"""The orchestrator's procedures on the core's chip and loops, without ROS.

``SimulatedGraph`` answers what the procedures ask of ``GraphClient``
(targets, holds, powers, inputs, readings, waits) from ``photonic_mesh``'s
``Chip`` and a ``ClosedLoop`` of every section, the screen's included, one
lockstep sample per tick, as the graph's section controllers run (no noise
model in the loops). Waits count samples, not seconds. ``run_experiment``
does what ``photonic mvm`` does: bring-up, program, products. The graph
tests cover the same procedures through the real services; this runs them
in seconds, for tests and for benchmarks over many seeds.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np
from photonic_mesh.chip import Chip
from photonic_mesh.structure import GENERATOR_SECTION
from photonic_mesh.closed_loop import ClosedLoop, controller_config, set_laser_for_plan
from photonic_mesh.metrics import fidelity, fidelity_free_output_phases
from photonic_mesh.mvm import combined_errors, MvmErrors
from photonic_mesh.verify import ReceiverFit

from .analysis import measure, Reading
from .bringup import characterise
from .errors import OrchestratorError
from .parameters import parameter_table
from .operations import ComposedOperations
from .planning import Planner
from .products import multiply
from .program import program_mesh, ProgramOutcome


class _States(Mapping[str, Any]):
    """Each section's latest state, read when asked, as ``MeshMonitor.states`` is kept."""

    def __init__(self, graph: 'SimulatedGraph') -> None:
        self._graph = graph

    def __getitem__(self, section_id: str) -> SimpleNamespace:
        graph = self._graph
        bank, i = graph.loop.bank, graph.index[section_id]
        return SimpleNamespace(sample=graph.monitor.latest_sample,
                               heater_power_w=float(bank.power[i]),
                               measured_pr=float(bank.last_pr[i]), target_pr=bank.target[i],
                               amplitude=float(graph.loop.last_amplitude[i]),
                               slope=int(bank.slope[i]), locked=bool(bank.locked[i]),
                               saturated=bool(bank.saturated[i]), active=bool(bank.active[i]))

    def __iter__(self) -> Iterator[str]:
        return iter(self._graph.index)

    def __len__(self) -> int:
        return len(self._graph.index)


class _Monitor:
    """What the procedures read of ``MeshMonitor``: states, darks, the latest sample."""

    def __init__(self, graph: 'SimulatedGraph', dt: float) -> None:
        self._graph = graph
        self.sample_period_s = dt
        self.dark_count = 0
        self._dark_currents = np.zeros(0)
        self._prs: dict[str, list[float]] = {s: [] for s in graph.loop.section_ids}

    @property
    def latest_sample(self) -> int:
        return self._graph.loop.ticks - 1

    @property
    def states(self) -> _States:
        return _States(self._graph)

    def record(self, prs: np.ndarray) -> None:
        bank = self._graph.loop.bank
        for s, i in self._graph.index.items():
            if bank.active[i]:
                self._prs[s] = (self._prs[s] + [float(prs[i])])[-10:]

    def set_dark(self, currents: np.ndarray, count: int) -> None:
        self._dark_currents, self.dark_count = currents, count

    def pr_mean(self, section_id: str) -> float:
        values = self._prs[section_id]
        return float(np.mean(values)) if values else float('nan')

    def dark(self) -> tuple[np.ndarray, np.ndarray]:
        outputs, receivers = self._graph.reading_slots
        return self._dark_currents[outputs], self._dark_currents[receivers]

    def dark_all(self) -> np.ndarray:
        return self._dark_currents[:self._graph.structure.n_transparent]


class SimulatedGraph(ComposedOperations):
    """``GraphClient``'s operations on a simulated chip (module docstring).

    ``parameters`` override the orchestrator's defaults (``parameter_table``);
    time limits in seconds become limits in samples of ``dt``.
    """

    def __init__(self, chip: Chip, parameters: dict[str, Any] | None = None,
                 dt: float = 1e-3, **controller: Any) -> None:
        self.chip, self.structure, self.dt = chip, chip.structure, dt
        self.loop = ClosedLoop(chip, controller_config(chip.profile, **controller), dt=dt,
                               sections=chip.structure.all_sections, noise_aware=False)
        self.index = {s: i for i, s in enumerate(self.loop.section_ids)}
        self.pr_sections = self.structure.section_ids
        self.mesh_sections = tuple(s for s in self.pr_sections if s != GENERATOR_SECTION)
        self.screen = self.structure.screen_section_ids
        self.targets: dict[str, tuple[float, int]] = {}
        self.changed_at = -1
        self.receiver_fit: ReceiverFit | None = None
        self.logger = logging.getLogger(__name__)   # warnings reach stderr, as a node's
        self._params = {name: default for name, default, _ in parameter_table()}
        self._params.update(parameters or {})
        outputs, receivers = self.structure.reading_indices()
        self.reading_slots = outputs, receivers.T      # a Reading's receivers are (4, n)
        self._screen_sections = [self.index[s] for s in self.screen]
        # Every screen heater (out_r0 has no loop), as the ground-truth log takes them.
        self._screen_heaters = [k for k, h in enumerate(self.structure.heater_ids)
                                if h.startswith('out_r')]
        self.screen_off_phases = np.zeros(len(self._screen_heaters))
        self.monitor = _Monitor(self, dt)
        self.loop.bank.active[:] = False     # every loop holds until a procedure runs it
        self.loop.set_powers(np.zeros(len(self.index)))
        self._tick()

    def param(self, name: str) -> Any:
        return self._params[name]

    def _tick(self) -> np.ndarray:
        prs = self.loop.tick()
        self.monitor.record(prs)
        if self.screen and not self.loop.bank.power[self._screen_sections].any():
            # Evaluation only: the screen's phases at zero drive, the output reference.
            self.screen_off_phases = self.chip.heater_phases[self._screen_heaters]
        return self.loop.last_currents

    def _limit(self, timeout_s: float) -> int:
        return max(1, int(round(timeout_s / self.dt)))

    async def until(self, predicate: Callable[[], bool], timeout_s: float, what: str,
                    goal: Any = None, on_slice: Callable[[], None] | None = None) -> None:
        for _ in range(self._limit(timeout_s)):
            if predicate():
                return
            self._tick()
        raise OrchestratorError(f'{what}: not within {timeout_s:g} s')

    async def ensure_dark(self) -> None:
        needed = int(self.param('dark_samples'))
        if self.monitor.dark_count >= needed:
            return
        self.chip.laser_on = False
        try:
            currents = np.mean([self._tick() for _ in range(needed)], axis=0)
        finally:
            self.chip.laser_on = True
        self.monitor.set_dark(currents, needed)
        self._tick()

    async def set_active(self, sections: tuple[str, ...], active: bool) -> None:
        self.loop.bank.active[[self.index[s] for s in sections]] = active

    async def set_targets(self, targets: dict[str, tuple[float, int]]) -> None:
        bank = self.loop.bank
        target, slope = bank.target.copy(), bank.slope.copy()
        changed = np.zeros(target.size, dtype=bool)
        for s, (pr, sign) in targets.items():
            i = self.index[s]
            target[i], slope[i], changed[i] = pr, sign, True
        bank.set_targets(target, slope, changed)
        self.targets.update(targets)

    async def set_powers(self, powers: dict[str, float]) -> int:
        bank = self.loop.bank
        bank.power[[self.index[s] for s in powers]] = list(powers.values())
        self.loop.set_powers(bank.power)
        return self._changed(self.loop.ticks)

    async def sweep(self, powers: dict[str, np.ndarray], points: int, samples: int
                    ) -> tuple[np.ndarray, int, int]:
        bank, first = self.loop.bank, self.loop.ticks
        swept = [self.index[s] for s in powers]
        columns = np.array(list(powers.values())).reshape(len(swept), points)
        rows = []
        for k in range(points):
            if swept:
                bank.power[swept] = columns[:, k]
                self.loop.set_powers(bank.power)
            self._tick()   # the reading the graph skips
            rows.append(np.mean([self._tick() for _ in range(samples)], axis=0))
        return (np.array(rows)[:, :self.structure.n_transparent], first,
                self._changed(self.loop.ticks - 1))

    def _changed(self, sample: int) -> int:
        self.changed_at = max(self.changed_at, sample)
        return sample

    async def set_input_vector(self, vector: np.ndarray) -> tuple[np.ndarray, int]:
        return self.chip.set_input_vector(vector), self._changed(self.loop.ticks)

    async def set_laser_for(self, plan: Any) -> None:
        if self.structure.input_stage == 'modulators' and self.param('detector_linear_max_w'):
            set_laser_for_plan(self.chip, plan)
            self._changed(self.loop.ticks)

    async def wait_settled(self, sections: tuple[str, ...], timeout_s: float, what: str,
                           goal: Any = None, on_slice: Callable[[], None] | None = None,
                           after: int | None = None) -> int:
        wanted = [self.index[s] for s in sections]
        past = max(self.monitor.latest_sample, -1 if after is None else after)
        bank = self.loop.bank
        await self.until(lambda: self.monitor.latest_sample > past
                         and bool(np.all(bank.settled[wanted])), timeout_s, what)
        return self._changed(self.monitor.latest_sample)

    async def samples(self, count: int, laser_on: bool = True, goal: Any = None,
                      after: int | None = None) -> Reading:
        start = max(self.monitor.latest_sample, self.changed_at, -1 if after is None else after)
        while self.loop.ticks <= start:
            self._tick()
        first = self.loop.ticks
        mean = np.mean([self._tick() for _ in range(count)], axis=0)
        outputs, receivers = self.reading_slots
        return Reading(mean[outputs], mean[receivers], first, self.loop.ticks - 1, count,
                       mean[:self.structure.n_transparent])

    def measure(self, reading: Reading) -> tuple[np.ndarray, np.ndarray]:
        return measure(reading.outputs_a, reading.receivers_a, *self.monitor.dark(),
                       self.receiver_fit)


@dataclass(frozen=True)
class ExperimentResult:
    """One simulated ``photonic mvm``: the program's outcome, the truth and the products."""

    outcome: ProgramOutcome
    true_fidelity: float              # output phases against the screen-off reference
    true_fidelity_free_output_phases: float
    true_unitary: np.ndarray
    errors: MvmErrors
    samples: int


def run_experiment(chip: Chip, unitary: np.ndarray, inputs: list[np.ndarray],
                   parameters: dict[str, Any] | None = None,
                   bring_up: tuple[int, int, int] | None = None,
                   **controller: Any) -> ExperimentResult:
    """Bring up (``(passes, points, samples)``), program ``unitary``, run ``inputs``."""
    if chip.structure.input_stage != 'modulators':
        raise ValueError('run_experiment needs a mesh chip (input modulators)')
    parameters = {**(parameters or {}), 'characterisation': bring_up is not None}
    graph = SimulatedGraph(chip, parameters, **controller)
    planner = Planner(chip.structure, 'mesh', str(graph.param('acquisition')))

    async def experiment() -> tuple[ProgramOutcome, MvmErrors]:
        model = None
        if bring_up is not None:
            found, _, _ = await characterise(graph, *bring_up)
            model = found.model
        phases, plan = planner.plan(unitary, chip.structure.layout.topology,
                                    int(graph.param('seed')), model)
        outcome = await program_mesh(graph, planner, unitary, phases, plan,
                                     float(graph.param('lock_timeout_s')), None, lambda: None)
        results = [(await multiply(graph, outcome.programmed, x,
                                   int(graph.param('average_samples'))))[0] for x in inputs]
        return outcome, combined_errors(results)

    outcome, errors = asyncio.run(experiment())
    truth = chip.truth().unitary
    reference = np.exp(1j * graph.screen_off_phases) if graph.screen else np.ones(0)
    referenced = reference[:, None] * truth if graph.screen else truth
    return ExperimentResult(outcome, fidelity(unitary, referenced),
                            fidelity_free_output_phases(unitary, truth), truth, errors,
                            graph.loop.ticks)
