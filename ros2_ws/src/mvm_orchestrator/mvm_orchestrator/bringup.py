"""The bring-up over the graph: the core's ``Characteriser.procedure`` run step by step.

Each ``Sweep`` step gives every held section whose power changes in it a
schedule of its powers, one ``set_power`` call each, timed by the chip's
samples (``GraphClient.sweep``), and answers with each point's mean of
every detector, dark subtracted; ``SetInput`` applies the input. The model
found is published, latched, as a ``PassiveModel`` message. No rclpy: the
driver runs on a ``GraphClient``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from photonic_interfaces.msg import PassiveModel as PassiveModelMsg
from photonic_interfaces.srv import Characterise
from photonic_mesh.characterisation import Characterisation, Characteriser, SetInput
from photonic_mesh.correction import PassiveModel
from photonic_mesh.mesh import MeshLayout

from .errors import OrchestratorError

if TYPE_CHECKING:
    from .graph import GraphClient


async def characterise(graph: GraphClient, passes: int, points: int, samples: int
                       ) -> tuple[Characterisation, int, int]:
    """Run the bring-up procedure through the graph; the model and its first and last sample.

    Every section holds (the screen's too); each sweep point skips one
    sample after the change and averages ``samples`` readings of every
    detector, dark subtracted.
    """
    structure = graph.structure
    if structure.input_stage != 'modulators':
        raise OrchestratorError('characterise needs a chip with input modulators (a mesh '
                                'chip)')
    if not graph.param('characterisation'):
        raise OrchestratorError('the orchestrator reads only the output detectors: start '
                                'it with the parameter characterisation: true')
    # Called at once after a start, the chip may not be up yet (a lockstep chip
    # publishes once every section is connected): its services come with it.
    await graph.until(lambda: graph.monitor.latest_sample >= 0,
                      float(graph.param('lock_timeout_s')), 'waiting for the chip to publish')
    await graph.ensure_dark()
    dark = graph.monitor.dark_all()
    sections = graph.mesh_sections + graph.screen
    await graph.set_active(sections, False)
    rng = np.random.default_rng(int(graph.param('seed')))
    procedure = Characteriser(structure, float(graph.param('power_per_2pi_w')),
                              float(graph.param('heater_p_max_w')), rng,
                              points).procedure(passes)
    held: dict[str, float] = {}
    answer: np.ndarray | None = None
    first = last = -1
    while True:
        try:
            step = procedure.send(answer)
        except StopIteration as done:
            found: Characterisation = done.value
            break
        if isinstance(step, SetInput):
            await graph.set_input_vector(step.vector)
            answer = None
            continue
        columns = {h: step.powers_w[:, k] for k, h in enumerate(structure.heater_ids)
                   if h in sections}
        changed = {h: p for h, p in columns.items() if np.any(p != held.get(h, np.nan))}
        rows, first_read, last = await graph.sweep(changed, len(step.powers_w), samples)
        held.update({h: float(p[-1]) for h, p in changed.items()})
        first = first_read if first < 0 else first
        answer = rows - dark
    return found, first, last


def passive_model_message(model: PassiveModel, first: int, last: int) -> PassiveModelMsg:
    """Build the ``passive_model`` message of a measured mesh (the caller stamps it)."""
    message = PassiveModelMsg(site_ids=[s.name for s in model.layout.sites],
                              first_sample=first, last_sample=last)
    message.coupler_errors_rad = [float(v) for v in model.coupler_errors.ravel()]
    message.arm_transmission = [float(v) for v in model.arm_transmission.ravel()]
    message.detector_gain = [float(v) for v in model.detector_gain.ravel()]
    return message


def fill_characterise_response(response: Characterise.Response, found: Characterisation,
                               first: int, last: int) -> None:
    """Fill a successful characterise response and its message."""
    errors = found.model.coupler_errors
    response.success = True
    response.samples_used = max(0, last - first + 1)
    response.first_sample, response.last_sample = max(first, 0), max(last, 0)
    response.message = (f'characterised {len(found.model.layout.sites)} MZIs in '
                        f'{response.samples_used} samples: coupler errors '
                        f'{1e3 * np.sqrt(np.mean(errors ** 2)):.1f} mrad rms; later programs '
                        'plan for the measured mesh')


def load_model(path: str, layout: MeshLayout) -> PassiveModel | None:
    """Read a bring-up's saved model (``save_model``); None if ``path`` is empty or absent."""
    if not path or not Path(path).exists():
        return None
    try:
        return PassiveModel.from_dict(json.loads(Path(path).read_text()), layout)
    except (OSError, ValueError) as error:  # JSONDecodeError is a ValueError
        raise OrchestratorError(f'passive_model_file {path}: {error}') from None


def save_model(path: str, model: PassiveModel, first: int, last: int) -> None:
    """Write the model as JSON, atomically (a crash leaves the old file or the new one)."""
    target = Path(path)
    temporary = target.with_name(f'.{target.name}.tmp')
    temporary.write_text(json.dumps({**model.to_dict(), 'first_sample': first,
                                     'last_sample': last}, indent=1))
    os.replace(temporary, target)
