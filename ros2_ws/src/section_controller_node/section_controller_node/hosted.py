"""Host one SectionController per section of a chip in one process, on one executor.

Usage (arguments before ``--ros-args`` are this program's)::

    hosted --chip paper|mesh [--n-modes N] [--topology clements|reck]
           [--sections id1,id2,...] [--autostart]
           [--ros-args --params-file controllers.yaml]

Every node is named after its section in ``/mesh``; the structural
parameters (``section_id``, ``chip``, ``n_modes``, ``topology`` and, with
``--autostart``, ``autostart``) are set per node as parameter overrides and
win over a parameter file. Everything else comes from ``--ros-args``, e.g. a
parameter file keyed by node (``/mesh/mzi_c0_r0_phi:``) or ``/**:`` for values
common to all, which rclpy applies to each node. One process and the
EventsExecutor (``photonic_ros.runner``) keep a large mesh cheap: separate
processes cost ~70 MB each (DESIGN.md).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, Optional, Sequence

from photonic_mesh.structure import CHIP_KINDS, make_structure
from photonic_mesh.mesh import TOPOLOGIES
from photonic_ros import names, runner
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from .section_controller import build_or_exit, SectionController


def build_parser() -> argparse.ArgumentParser:
    """Command-line parser of the ``hosted`` executable (ROS arguments removed first)."""
    parser = argparse.ArgumentParser(
        prog='hosted',
        description='Run one section controller per section of a chip in one process.',
        epilog='Other parameters: --ros-args --params-file FILE (keyed by /mesh/<section_id> '
               'or /**).')
    parser.add_argument('--chip', choices=CHIP_KINDS, default='paper',
                        help='chip kind (default: paper)')
    parser.add_argument('--n-modes', type=int, default=2,
                        help='number of modes of a mesh chip (default: 2)')
    parser.add_argument('--topology', choices=TOPOLOGIES, default='clements',
                        help='mesh topology (default: clements)')
    parser.add_argument('--sections', default='',
                        help='comma-separated section ids to host (default: all of the chip)')
    parser.add_argument('--autostart', action='store_true',
                        help='configure and activate every node right after start')
    return parser


def section_ids(chip: str, n_modes: int, topology: str,
                sections: Optional[Sequence[str]] = None) -> list[str]:
    """Return the sections to host: all of the chip's, or the given ones checked against it."""
    structure = make_structure(chip, n_modes, topology)
    if not sections:
        return list(structure.all_section_ids)
    chosen: list[str] = []
    for section_id in sections:
        structure.section(section_id)  # ValueError naming the valid ids
        if section_id in chosen:
            raise ValueError(f'section {section_id!r} given twice')
        chosen.append(section_id)
    return chosen


def make_section_controllers(chip: str, n_modes: int, topology: str,
                             sections: Optional[Sequence[str]] = None,
                             autostart: bool = False,
                             **node_kwargs: Any) -> list[SectionController]:
    """Create one SectionController per section, named ``/mesh/<section_id>``.

    ``node_kwargs`` go to every node (e.g. ``context``). If a node fails to
    build, the ones already built are destroyed and the error is raised.
    """
    ids = section_ids(chip, n_modes, topology, sections)
    nodes: list[SectionController] = []
    try:
        for section_id in ids:
            overrides = [Parameter('section_id', value=section_id),
                         Parameter('chip', value=chip),
                         Parameter('n_modes', value=int(n_modes)),
                         Parameter('topology', value=topology)]
            if autostart:
                overrides.append(Parameter('autostart', value=True))
            nodes.append(SectionController(section_id, namespace=names.MESH_NAMESPACE,
                                           parameter_overrides=overrides, **node_kwargs))
    except BaseException:
        for node in nodes:
            node.destroy_node()
        raise
    return nodes


def main(args: Optional[list[str]] = None) -> None:
    """Entry point of the ``hosted`` executable; ``args`` is a full argv (program name first)."""
    argv = list(sys.argv if args is None else args)
    parser = build_parser()
    options = parser.parse_args(remove_ros_args(argv)[1:])
    sections = [s.strip() for s in options.sections.split(',') if s.strip()]
    try:
        section_ids(options.chip, options.n_modes, options.topology, sections)
    except ValueError as error:
        parser.error(str(error))
    runner.run(lambda: build_or_exit(
        lambda: make_section_controllers(options.chip, options.n_modes, options.topology,
                                         sections, options.autostart), 'hosted'), argv)


if __name__ == '__main__':
    main()
