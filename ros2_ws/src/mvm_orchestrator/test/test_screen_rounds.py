"""When ``calibration.relock`` relocks the mesh after a screen lock, and when it ends.

The receivers' readings are scripted: what matters here is the order of the
locks, not the physics (test_procedures.py runs the rounds on a chip).
"""

import asyncio
from types import SimpleNamespace

import numpy as np

from mvm_orchestrator import calibration
from mvm_orchestrator.calibration import SCREEN_HEAT_RAD, SCREEN_TOLERANCE_RAD


class Logger:
    def __init__(self) -> None:
        self.warnings: list[str] = []

    def warning(self, text: str) -> None:
        self.warnings.append(text)


class Graph:
    mesh_sections = ('m',)

    def __init__(self) -> None:
        self.logger = Logger()

    def param(self, name: str) -> float:
        return 1.0

    async def set_active(self, sections, active) -> None:
        pass

    async def set_input_vector(self, vector):
        return vector, 0


def run_rounds(monkeypatch, readings, screen_locks):
    """Relock with receivers reading ``readings`` in turn; return the steps taken."""
    steps: list[str] = []
    readings, screen_locks = iter(readings), iter(screen_locks)

    async def lock_mesh(*args):
        steps.append('mesh')

    async def read(*args):
        steps.append('read')
        return np.array(next(readings))

    async def lock_screen_here(*args):
        steps.append('screen')
        return np.array(next(screen_locks))

    monkeypatch.setattr(calibration, 'lock_mesh', lock_mesh)
    monkeypatch.setattr(calibration, '_read_screen', read)
    monkeypatch.setattr(calibration, '_lock_screen_here', lock_screen_here)
    graph = Graph()
    plan = SimpleNamespace(calibration_vector=np.ones(3))
    screen = SimpleNamespace(vector=np.ones(3))
    assert asyncio.run(calibration.relock(graph, plan, ('column',), screen, np.zeros(2))) \
        is screen
    return steps, graph.logger.warnings


def test_a_mesh_that_lands_within_tolerance_ends_the_rounds(monkeypatch):
    steps, warnings = run_rounds(monkeypatch, [[0.004, -0.003]], [])
    assert steps == ['mesh', 'read'] and not warnings


def test_a_small_screen_move_ends_the_rounds_on_the_screen_lock(monkeypatch):
    # 20 mrad off per receiver: heater out_r2 moves 40 mrad, under SCREEN_HEAT_RAD.
    off = 0.02
    assert 2 * off < SCREEN_HEAT_RAD and off > SCREEN_TOLERANCE_RAD
    steps, warnings = run_rounds(monkeypatch, [[off, off]], [[0.001, 0.0]])
    assert steps == ['mesh', 'read', 'screen'] and not warnings


def test_a_large_screen_move_relocks_the_mesh_until_a_move_is_small(monkeypatch):
    # Each receiver under SCREEN_HEAT_RAD, their sum (the last heater's move) over it.
    big = [0.6 * SCREEN_HEAT_RAD, 0.6 * SCREEN_HEAT_RAD]
    steps, warnings = run_rounds(monkeypatch, [big, [0.03, 0.0]], [[0.0, 0.0], [0.0, 0.001]])
    assert steps == ['mesh', 'read', 'screen', 'mesh', 'read', 'screen'] and not warnings


def test_rounds_that_never_settle_end_with_a_warning(monkeypatch):
    big = [1.5 * SCREEN_HEAT_RAD, 0.0]
    rounds = calibration.SCREEN_ROUNDS
    steps, warnings = run_rounds(monkeypatch, [big] * (rounds + 1), [[0.0, 0.0]] * rounds)
    assert steps == ['mesh'] + ['read', 'screen', 'mesh'] * rounds + ['read']
    (warning,) = warnings
    assert f'did not settle together in {rounds} rounds' in warning
    assert f'{1.5e3 * SCREEN_HEAT_RAD:.1f} mrad off' in warning


def test_a_screen_that_cannot_lock_within_tolerance_is_said(monkeypatch):
    steps, warnings = run_rounds(monkeypatch, [[0.02, 0.0]], [[0.009, 0.0]])
    assert steps == ['mesh', 'read', 'screen']
    (warning,) = warnings
    assert 'in 1 round: the receivers read up to 9.0 mrad off' in warning


def test_a_move_just_over_the_bound_relocks(monkeypatch):
    move = 1.01 * SCREEN_HEAT_RAD
    steps, _ = run_rounds(monkeypatch, [[move, 0.0], [0.0, 0.0]], [[0.0, 0.0]])
    assert steps == ['mesh', 'read', 'screen', 'mesh', 'read']
