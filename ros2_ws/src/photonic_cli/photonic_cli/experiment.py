"""``photonic mvm``: program a target through the orchestrator and run products.

A client of the graph ``photonic up`` started: it sends the ProgramMesh goal
(printing feedback), calls ``/orchestrator/multiply`` for every input of the
config's experiment, prints the table with Eq. 5 bits beside the paper's
(7.01 bits power, 8.04 bits = 23.9 mrad phase) and writes a JSON report.

For evaluation only it also listens to ``/chip/ground_truth`` and reports
the fidelity the chip really has once programmed: with output phases free,
and (mesh chips) against the output reference the orchestrator calibrated,
the screen's phases at zero drive at ``calibration_sample``.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from photonic_mesh.metrics import MvmErrors

from .graph_config import GraphConfig
from .progress import Progress

PAPER_POWER_BITS = 7.01
PAPER_PHASE_BITS = 8.04


class ExperimentError(Exception):
    """The experiment could not be completed; the message says where."""


def _spin_until(executor: Any, condition: Any, timeout_s: float, what: str,
                stop: threading.Event) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if stop.is_set():
            raise ExperimentError(f'stopped while {what}')
        if time.monotonic() > deadline:
            raise ExperimentError(f'{what}: nothing within {timeout_s:g} s')
        executor.spin_once(timeout_sec=0.1)


def _wait(executor: Any, future: Any, timeout_s: float, what: str,
          stop: threading.Event) -> Any:
    _spin_until(executor, future.done, timeout_s, what, stop)
    return future.result()


GOAL_RESPONSE_S = 10.0


def _send_goal(executor: Any, action: Any, goal: Any, on_feedback: Any,
               stop: threading.Event, timeout_s: float) -> Any:
    """Send the program goal; send it again every GOAL_RESPONSE_S until ``timeout_s``.

    Right after a client appears, the server's response can be lost while
    Fast DDS still matches the client's reader ("failed to send response
    (timeout)"): the goal runs but its client never hears of it. While a
    16x16 graph starts, that lasted over 30 s. The next goal preempts the
    lost one, so resending is safe.
    """
    deadline = time.monotonic() + timeout_s
    tries = 0
    while True:
        tries += 1
        future = action.send_goal_async(goal, feedback_callback=on_feedback)
        wait_s = min(GOAL_RESPONSE_S, max(0.0, deadline - time.monotonic()))
        try:
            return _wait(executor, future, wait_s, 'sending the goal', stop)
        except ExperimentError:
            if stop.is_set():
                raise
            if time.monotonic() >= deadline:
                raise ExperimentError(f'sending the goal: no answer within {timeout_s:g} s '
                                      f'({tries} tries)') from None
            print(f'photonic mvm: no answer to the goal within {GOAL_RESPONSE_S:g} s; '
                  'sending it again', file=sys.stderr, flush=True)


def summary(products: list[dict[str, Any]]) -> dict[str, float]:
    """Eq. 5 bits and RMS errors over products."""
    errors = MvmErrors(np.concatenate([p['power_errors'] for p in products]),
                       np.concatenate([p['phase_errors'] for p in products]))
    return {'power_bits': errors.power_bits, 'phase_bits': errors.phase_bits,
            'power_rmse': errors.power_rmse, 'phase_rmse_rad': errors.phase_rmse,
            'phase_mean_abs_rad': float(np.mean(np.abs(errors.phase_errors))),
            'products': len(products)}


class GroundTruthLog:
    """The screen heaters' phases while they are off, per sample, and the latest matrix.

    Evaluation only. ``listen`` subscribes at once when the chip waits for
    this reader too (``photonic mvm`` starting the chip adds one to its
    ``wait_for_observers``); otherwise once the chip publishes, since an earlier
    subscription would take the place the chip keeps for the recorder. It asks
    for what the chip offers (transient local, the lockstep depth), so a late
    match still brings the samples the chip holds.
    """

    KEEP_SAMPLES = 100_000

    def __init__(self) -> None:
        self.screen: dict[int, np.ndarray] = {}
        self.latest: Any = None
        self.first_heard: float | None = None   # time.monotonic() of the chip's first sample
        self._screen_heaters: list[int] | None = None  # found in the first message

    def on_message(self, msg: Any) -> None:
        """Store one GroundTruth message."""
        self.heard()
        self.latest = msg
        if self._screen_heaters is None:
            self._screen_heaters = [i for i, h in enumerate(msg.heater_ids)
                                    if h.startswith('out_r')]
        screen = self._screen_heaters
        if screen and not np.any(np.asarray(msg.heater_powers_w)[screen]):
            self.screen[int(msg.sample)] = np.asarray(msg.heater_phases_rad)[screen]
            if len(self.screen) > self.KEEP_SAMPLES:
                del self.screen[min(self.screen)]

    def heard(self) -> None:
        """Note the time of the chip's first sample, if it is the first heard."""
        if self.first_heard is None:
            self.first_heard = time.monotonic()

    def listen(self, node: Any, at_once: bool) -> None:
        """Subscribe to the ground truth now, or once the chip's first reading arrives."""
        from photonic_interfaces.msg import GroundTruth, Photocurrents
        from photonic_ros import names, qos
        if at_once:
            node.create_subscription(GroundTruth, names.GROUND_TRUTH, self.on_message,
                                     qos.GROUND_TRUTH_PUB)
            return
        subscriptions: list[Any] = []

        def on_first_reading(_: Any) -> None:
            self.heard()
            if len(subscriptions) == 1:
                subscriptions.append(node.create_subscription(
                    GroundTruth, names.GROUND_TRUTH, self.on_message, qos.GROUND_TRUTH_PUB))
                # One reading was all it needed: every later one cost the chip a send.
                node.destroy_subscription(subscriptions[0])
        subscriptions.append(node.create_subscription(
            Photocurrents, names.PHOTOCURRENTS, on_first_reading, qos.LOCKSTEP))

    def fidelities(self, target: np.ndarray, calibration_sample: int) -> dict[str, Any]:
        """Fidelity of the latest matrix, free and against the calibrated reference.

        With an output screen, ``fidelity`` needs the screen's phases while
        off at the calibration; when none was heard it is None and
        ``fidelity_unavailable`` says why (a figure without that reference
        would measure the screen's own phases, not the programming).
        """
        from photonic_mesh.metrics import fidelity, fidelity_free_output_phases
        msg = self.latest
        if msg is None:
            raise ExperimentError('no ground truth heard on /chip/ground_truth')
        n = int(msg.n_modes)
        actual = (np.asarray(msg.unitary_real) + 1j * np.asarray(msg.unitary_imag)
                  ).reshape(n, n)
        result: dict[str, Any] = {
            'sample': int(msg.sample),
            'fidelity_free_output_phases': fidelity_free_output_phases(target, actual),
            'unitary_real': actual.real.tolist(), 'unitary_imag': actual.imag.tolist()}
        if not self._screen_heaters:
            result['fidelity'] = fidelity(target, actual)
            return result
        before = [k for k in self.screen if k <= calibration_sample]
        if not before:
            heard = (f'the earliest heard was sample {min(self.screen)}' if self.screen
                     else 'none was heard')
            result['fidelity'] = None
            result['fidelity_unavailable'] = (
                f'no ground truth with the output screen off at or before the calibration '
                f'sample {calibration_sample} ({heard})')
            return result
        reference = np.exp(-1j * self.screen[max(before)])
        result['fidelity'] = fidelity(target, np.conj(reference)[:, None] * actual)
        result['reference_sample'] = max(before)
        return result

    def describe(self, figures: dict[str, Any]) -> str:
        """One line of what ``fidelities`` found."""
        free = f'{figures["fidelity_free_output_phases"]:.6f} with output phases free'
        if figures['fidelity'] is None:
            return (f'ground truth (evaluation only, sample {figures["sample"]}): fidelity '
                    f'{free}; against the calibration: unavailable, '
                    f'{figures["fidelity_unavailable"]}')
        return (f'ground truth (evaluation only, sample {figures["sample"]}): fidelity '
                f'{figures["fidelity"]:.6f}, {free}'
                + (' (output phases against the screen-off reference of the calibration)'
                   if 'reference_sample' in figures else ''))


class Experiment:
    """Runs on its own rclpy context in a thread beside the supervised graph."""

    def __init__(self, config: GraphConfig, report: Path | None, timeout_s: float,
                 truth_at_start: bool = False) -> None:
        assert config.orchestrator is not None
        self.config = config
        self.report = report
        self.timeout_s = timeout_s
        self.truth_at_start = truth_at_start   # the chip waits for our ground-truth reader
        self.stop = threading.Event()
        self.started = time.monotonic()   # the graph's processes were started just before
        self.code: int | None = None
        self.error = ''
        self.results: dict[str, Any] = {}
        self.thread = threading.Thread(target=self._run, name='photonic_mvm', daemon=True)

    def start(self) -> None:
        """Start the experiment thread."""
        self.thread.start()

    def _run(self) -> None:
        try:
            self.results = self.run()
            self.code = 0
        except ExperimentError as error:
            self.error = str(error)
            self.code = 1

    def run(self) -> dict[str, Any]:
        """Program, multiply, print and report; raises ExperimentError."""
        import rclpy
        from rclpy.action import ActionClient
        from photonic_interfaces.action import ProgramMesh
        from photonic_interfaces.srv import MatrixVectorProduct
        from photonic_ros.runner import make_executor
        from rich.console import Console

        console = Console()
        if not console.is_terminal:
            console = Console(width=160)  # logs and pipes: one line per product
        orchestrator = self.config.orchestrator
        assert orchestrator is not None
        n = self.config.structure.layout.n_modes
        target = orchestrator.target_matrix(n)
        inputs = orchestrator.input_vectors(n)
        context = rclpy.Context()
        rclpy.init(context=context, signal_handler_options=rclpy.SignalHandlerOptions.NO)
        node = rclpy.create_node('photonic_mvm', context=context)
        executor = make_executor('single', context)
        executor.add_node(node)
        truth = GroundTruthLog()
        truth.listen(node, self.truth_at_start)
        progress = Progress(console)
        try:
            progress.show('starting the graph')
            action = ActionClient(node, ProgramMesh, '/orchestrator/program')
            sections = set(self.config.sections)

            def started() -> bool:
                up = sum(1 for name, space in node.get_node_names_and_namespaces()
                         if space == '/mesh' and name in sections)
                progress.update(f'starting the graph: {up}/{len(sections)} section nodes '
                                'discovered, waiting for the orchestrator')
                return action.server_is_ready()
            # The whole graph starts meanwhile: at 16x16 on 2 cores that took over 30 s.
            _spin_until(executor, started, self.timeout_s,
                        "waiting for the orchestrator's program action", self.stop)
            goal = ProgramMesh.Goal(n_modes=n, unitary_real=target.real.ravel().tolist(),
                                    unitary_imag=target.imag.ravel().tolist())
            last = [0.0]

            def on_feedback(message: Any) -> None:
                fb = message.feedback
                if progress.live or time.monotonic() - last[0] > 1.0:
                    last[0] = time.monotonic()
                    progress.show(f'programming: {fb.sections_locked}/{fb.sections_total} '
                                  f'sections locked, worst PR error {fb.worst_pr_error:.2e}, '
                                  f'sample {fb.sample}', elapsed=True)
            # Created now, so it is matched both ways long before the first product.
            client = node.create_client(MatrixVectorProduct, '/orchestrator/multiply')
            marks = [('requested', time.monotonic())]
            bring_up = self._characterise(node, executor, console, progress)
            # A config without a bring-up skips the stage: it takes no time.
            marks.append(('characterise', marks[-1][1] if bring_up is None else time.monotonic()))
            progress.show('programming: sending the goal')
            handle = _send_goal(executor, action, goal, on_feedback, self.stop, self.timeout_s)
            outcome = _wait(executor, handle.get_result_async(), self.timeout_s, 'programming',
                            self.stop)
            program = outcome.result
            marks.append(('program', time.monotonic()))
            console.print(f'program: {program.message}')
            if not program.success:
                raise ExperimentError(f'programming failed: {program.message}')
            # Its reader joins after the chip's first reading: a short program can end first.
            _spin_until(executor, lambda: truth.latest is not None, 30.0,
                        'waiting for the ground truth on /chip/ground_truth', self.stop)
            true_figures = truth.fidelities(target, int(program.calibration_sample))
            console.print(truth.describe(true_figures))
            _spin_until(executor, client.service_is_ready, 30.0,
                        "waiting for the orchestrator's multiply service", self.stop)
            products = []
            first = time.monotonic()
            for k, x in enumerate(inputs):
                left = ((time.monotonic() - first) / k * (len(inputs) - k)) if k else None
                progress.show(f'product {k + 1}/{len(inputs)}'
                              + (f', about {left:.0f} s left' if left is not None else ''))
                request = MatrixVectorProduct.Request(input_real=x.real.tolist(),
                                                      input_imag=x.imag.tolist())
                response = _wait(executor, client.call_async(request), self.timeout_s,
                                 'a matrix-vector product', self.stop)
                if not response.success:
                    raise ExperimentError(f'product refused: {response.message}')
                products.append(_product_dict(response))
            marks.append(('products', time.monotonic()))
            progress.stop()
            results = self._report(program, products, true_figures, console, bring_up,
                                   self._timeline(truth.first_heard, marks))
        finally:
            progress.stop()
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=context)
        return results

    def _timeline(self, first_heard: float | None,
                  marks: list[tuple[str, float]]) -> dict[str, float]:
        """Wall seconds of the start (processes to the chip's first sample) and each stage.

        A stage's time counts from the first sample at the earliest: before
        it, every request waits for the graph to start.
        """
        first = marks[0][1] if first_heard is None else first_heard
        timeline = {'start_s': first - self.started}
        for (_, before), (stage, at) in zip(marks, marks[1:]):
            timeline[f'{stage}_s'] = max(0.0, at - max(before, first))
        timeline['total_s'] = marks[-1][1] - self.started
        return timeline

    def _characterise(self, node: Any, executor: Any, console: Any,
                      progress: Progress) -> dict[str, Any] | None:
        """Bring the mesh up through the orchestrator when the config asks for it."""
        orchestrator = self.config.orchestrator
        assert orchestrator is not None
        if orchestrator.characterise is None:
            return None
        from photonic_interfaces.srv import Characterise
        client = node.create_client(Characterise, '/orchestrator/characterise')
        _spin_until(executor, client.service_is_ready, self.timeout_s,
                    "waiting for the orchestrator's characterise service", self.stop)
        progress.show('bringing the mesh up (characterise: heater sweeps read by the '
                      "sections' own detectors)")
        request = Characterise.Request(**orchestrator.characterise)
        response = _wait(executor, client.call_async(request), self.timeout_s,
                         'the characterisation', self.stop)
        console.print(f'characterise: {response.message}')
        if not response.success:
            raise ExperimentError(f'characterisation failed: {response.message}')
        return {'message': response.message, 'samples_used': int(response.samples_used),
                'first_sample': int(response.first_sample),
                'last_sample': int(response.last_sample)}

    def _report(self, program: Any, products: list[dict[str, Any]],
                ground_truth: dict[str, Any], console: Any,
                bring_up: dict[str, Any] | None, timeline: dict[str, float]) -> dict[str, Any]:
        from rich.table import Table
        table = Table(title="matrix-vector products (measured by the chip's detectors and "
                      'calibrated receivers)')
        for column in ('input |x|^2', 'input phase', 'PR out (U x)', 'PR out measured',
                       'PR error', 'chi (U x) rad', 'chi measured rad', 'chi error mrad'):
            table.add_column(column, justify='right')
        for p in products:
            x = np.array(p['applied_real']) + 1j * np.array(p['applied_imag'])
            table.add_row(
                ' '.join(f'{v:.3f}' for v in np.abs(x) ** 2),
                ' '.join(f'{v:+.3f}' for v in np.angle(x) - np.angle(x[0])),
                ' '.join(f'{v:.4f}' for v in p['expected_power_ratios']),
                ' '.join(f'{v:.4f}' for v in p['measured_power_ratios']),
                ' '.join(f'{v:+.4f}' for v in p['power_errors']),
                ' '.join(f'{v:+.4f}' for v in p['expected_relative_phases']),
                ' '.join(f'{v:+.4f}' for v in p['measured_relative_phases']),
                ' '.join(f'{1e3 * v:+.1f}' for v in p['phase_errors']))
        console.print(table)
        paper_chip = self.config.structure.input_stage == 'generator'
        figures = summary(products)
        where = ('all nine vectors, as the paper' if paper_chip else
                 f'all {len(products)} products')
        console.print(
            f'power: {figures["power_bits"]:.2f} bits (paper {PAPER_POWER_BITS}), RMSE '
            f'{figures["power_rmse"]:.4f}; phase: {figures["phase_bits"]:.2f} bits '
            f'(paper {PAPER_PHASE_BITS}), mean |error| '
            f'{1e3 * figures["phase_mean_abs_rad"]:.1f} mrad (paper 23.9), RMSE '
            f'{1e3 * figures["phase_rmse_rad"]:.1f} mrad; over {where}')
        console.print(
            f"time: the chip's first sample {timeline['start_s']:.1f} s after the start, then "
            + ('' if bring_up is None else f'characterise {timeline["characterise_s"]:.1f} s, ')
            + f'program {timeline["program_s"]:.1f} s, {len(products)} products '
            f'{timeline["products_s"]:.1f} s; {timeline["total_s"]:.1f} s in all')
        results = {
            'config': self.config.source,
            'program': {'message': program.message, 'samples_to_lock': program.samples_to_lock,
                        'time_to_lock_s': program.time_to_lock_s,
                        'min_observability': program.min_observability,
                        'estimated_fidelity': program.estimated_fidelity,
                        'estimated_fidelity_free_output_phases':
                            program.estimated_fidelity_free_output_phases,
                        'verify_probes': int(program.verify_probes),
                        'amplitude_rmse': program.amplitude_rmse,
                        'phase_rmse_rad': program.phase_rmse_rad,
                        'receiver_offsets_rad': list(program.receiver_offsets_rad),
                        'calibration_sample': int(program.calibration_sample)},
            'ground_truth': ground_truth, 'products': products, 'summary': figures,
            'timeline': timeline,
            'paper': {'power_bits': PAPER_POWER_BITS, 'phase_bits': PAPER_PHASE_BITS}}
        if bring_up is not None:
            results['characterisation'] = bring_up
        if self.report is not None:
            self.report.parent.mkdir(parents=True, exist_ok=True)
            self.report.write_text(json.dumps(results, indent=2))
            console.print(f'report: {self.report}')
        return results


def _product_dict(response: Any) -> dict[str, Any]:
    fields = ('applied_real', 'applied_imag', 'expected_real', 'expected_imag',
              'measured_power_ratios', 'expected_power_ratios', 'measured_relative_phases',
              'expected_relative_phases', 'power_errors', 'phase_errors')
    result: dict[str, Any] = {f: [float(v) for v in getattr(response, f)] for f in fields}
    result['samples'] = [int(response.first_sample), int(response.last_sample)]
    return result
