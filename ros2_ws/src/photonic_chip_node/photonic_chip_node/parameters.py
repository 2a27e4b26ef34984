"""The chip node's parameters: one table, from which descriptors and validation come.

rclpy enforces the descriptors' ranges before the node's on-set callback
runs; ``check_parameter`` adds what a descriptor cannot say (allowed strings,
the profile's laser limit, section ids of this chip) and reads its numeric
bounds from the same table. Nothing here imports rclpy.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

from photonic_mesh.structure import CHIP_KINDS, ChipStructure
from photonic_mesh.mesh import TOPOLOGIES
from photonic_mesh.profiles import NoiseProfile, parameter_names, parse_overrides, PROFILES
from photonic_ros.params import descriptor
from rcl_interfaces.msg import ParameterDescriptor

CLOCK_MODES = ('lockstep', 'realtime')
ALL_SECTIONS = '*'
# Lists whose empty value must stay allowed however it is typed (see parameter_descriptor).
_LIST_PARAMETERS = ('expected_sections', 'profile_overrides')
# Longest id list an error message spells out in full.
_MAX_LISTED_IDS = 40

# Structural, hence read-only: name -> (default, description, integer range,
# float range, allowed strings).
STRUCTURAL_PARAMETERS: dict[str, tuple[Any, str, Any, Any, tuple[str, ...]]] = {
    'chip': ('paper', "'paper' (the paper's 3-stage chip: psi generator, one gate, one "
             "coherent receiver) or 'mesh' (N x N mesh with modulators, output phase screen "
             'and N-1 receivers)', None, None, CHIP_KINDS),
    'n_modes': (2, 'modes N of a mesh chip (ignored for the paper chip)', (2, 64),
                None, ()),
    'topology': ('clements', 'mesh layout of a mesh chip: clements (rectangular) or reck '
                 '(triangular)', None, None, TOPOLOGIES),
    'seed': (0, 'seed of the chip RNG (device parameters, drift, noise): the same seed gives '
             'the same run in lockstep', (0, 2 ** 63 - 1), None, ()),
    'noise_profile': ('paper', 'noise profile of photonic_mesh.profiles: ideal or paper',
                      None, None, tuple(sorted(PROFILES))),
    'profile_overrides': ([], "changes to the noise profile's parameters, each 'NAME=VALUE' "
                          "(e.g. 'command_latency_samples=2', 'rin_db_per_hz=none'), "
                          'applied when the chip is built', None, None, ()),
    'sample_rate_hz': (1000.0, 'detector sample rate (Hz); one chip step lasts '
                       '1 / sample_rate_hz of (simulated) time', None, (1.0, 1e5),
                       ()),
    'clock_mode': ('lockstep', 'lockstep: publish /clock and wait for every expected section '
                   'each sample (deterministic); realtime: free-run at sample_rate_hz on the '
                   'wall clock', None, None, CLOCK_MODES),
}

# name -> (default, description, read_only, integer range, float range).
RUNTIME_PARAMETERS: dict[str, tuple[Any, str, bool, Any, Any]] = {
    'lockstep_timeout_s': (1.0, 'lockstep: longest wall time (s) to wait for the answers to a '
                           'sample before stepping anyway (warned and counted)', False, None,
                           (0.001, 60.0)),
    'hold_after_silence_s': (3.0, 'lockstep: a section the chip has heard nothing from (no '
                             'command for any sample) for this long (s) while waiting for '
                             'it, or that has no command publisher left, is held at its last '
                             'command at a timeout and not waited for until it answers again',
                             False, None, (0.001, 600.0)),
    'startup_timeout_s': (30.0, 'lockstep: longest wall time (s) to wait, before sample 0, '
                          'until every expected section is connected (its heater command '
                          'publisher matched, its process reading the photocurrents)', False, None,
                          (0.0, 600.0)),
    'expected_sections': ([ALL_SECTIONS], "section ids the lockstep waits for; ['*'] means "
                          'every section of the chip, an empty list none', False, None, None),
    'dark_samples': (32, 'the first samples are taken with the laser off so controllers '
                     'measure dark current', True, (0, 2 ** 31 - 1), None),
    'max_samples': (0, 'stop stepping after this many samples (0: run forever)', False,
                    (0, 2 ** 63 - 1), None),
    'wait_for_observers': (0, 'lockstep: before sample 0 also wait for this many subscribers '
                           'of /chip/ground_truth (a recorder or evaluator that must see the '
                           'run from its start)', True, (0, 1000), None),
    'recorder_window': (0, 'lockstep: when > 0, publish sample k + 1 only once /chip/recorded '
                        'says a recorder holds every lockstep topic up to sample k - window, '
                        'so a recorder that must lose nothing sets the pace (0: off)', True,
                        (0, 1_000_000), None),
    'truth_every': (10, 'publish /chip/ground_truth (evaluation only) every this many samples, '
                    'and for the last sample when stepping stops (1: every sample)', False,
                    (1, 1_000_000), None),
    'drop_readings': (0.0, 'fault injection: the fraction of detector-group and receiver '
                      'messages not published, each lost at random (counted in /diagnostics)',
                      False, None, (0.0, 0.9)),
    'drop_commands': (0.0, 'fault injection: the fraction of received heater commands '
                      'ignored as if lost (counted in /diagnostics)', False, None, (0.0, 0.9)),
    'initial_voltage_v': (0.0, 'voltage (V) on every heater before its first command', True,
                          None, (0.0, 1000.0)),
    'laser_power_w': (0.0, 'light into the chip (W), from the next sample; 0 keeps the noise '
                      "profile's optical_power_w; at most its max_laser_power_w. The "
                      "orchestrator raises it so a plan's brightest waveguide reaches the "
                      "detectors' linear top", False, None, (0.0, 1.0)),
}


# One declaration: name, default, descriptor.
Declaration = tuple[str, Any, ParameterDescriptor]


def list_ids(ids: Sequence[str]) -> str:
    """Spell out ``ids``, or the first of them and how many there are."""
    if len(ids) <= _MAX_LISTED_IDS:
        return ', '.join(ids)
    shown = ', '.join(ids[:_MAX_LISTED_IDS // 2])
    return f'{shown}, ... ({len(ids)} in all)'


def parameter_descriptor(name: str, text: str, read_only: bool, int_range: Any,
                         float_range: Any) -> ParameterDescriptor:
    """Return the descriptor of one chip parameter."""
    constraints = ''
    if name == 'profile_overrides':
        constraints = f'each NAME=VALUE, NAME one of {", ".join(parameter_names())}'
    result = descriptor(text, read_only, float_range, int_range, constraints)
    if name in _LIST_PARAMETERS:
        # Dynamically typed so an empty list means "none" however it is
        # typed (rclpy makes [] a byte array; the command line leaves it
        # unset); check_parameter accepts lists of strings only.
        result.dynamic_typing = True
    return result


def structural_declarations() -> list[Declaration]:
    """Return the read-only parameters that shape the chip, declared before it is built."""
    declarations = []
    for name, (default, text, int_range, float_range, choices) in \
            STRUCTURAL_PARAMETERS.items():
        if choices:
            text = f'{text} (one of {", ".join(choices)})'
        declarations.append(
            (name, default, parameter_descriptor(name, text, True, int_range, float_range)))
    return declarations


def runtime_declarations() -> list[Declaration]:
    """Return the parameters declared once the chip's structure is known."""
    return [(name, default, parameter_descriptor(name, text, read_only, int_range, float_range))
            for name, (default, text, read_only, int_range, float_range)
            in RUNTIME_PARAMETERS.items()]


def expected_section_ids(value: Sequence[str] | None,
                         section_ids: Sequence[str]) -> tuple[str, ...]:
    """Return the sections an ``expected_sections`` value names; ``section_ids`` for '*'."""
    ids = list(value or ())
    if ids == [ALL_SECTIONS]:
        return tuple(section_ids)
    return tuple(dict.fromkeys(ids))


def check_expected_sections(value: Sequence[str] | None, structure: ChipStructure) -> str | None:
    """Return why ``value`` is not a valid ``expected_sections``, or None when it is."""
    is_list = value is None or isinstance(value, (list, tuple))
    if not is_list or any(not isinstance(i, str) for i in value or ()):
        return f'expected_sections must be a list of section ids, got {value!r}'
    ids = list(value or ())  # an empty list on the command line arrives as None
    if ids == [ALL_SECTIONS]:
        return None
    if ALL_SECTIONS in ids:
        return f"expected_sections: '{ALL_SECTIONS}' stands alone (all sections), got {ids}"
    unknown = [i for i in ids if i not in structure.all_section_ids]
    if unknown:
        return (f'expected_sections: no section {", ".join(unknown)} on this chip; valid '
                f'sections are {list_ids(structure.all_section_ids)} (or {[ALL_SECTIONS]} '
                'for all)')
    return None


def check_profile_overrides(value: Sequence[str] | None) -> str | None:
    """Return why ``value`` is not a valid ``profile_overrides``, or None when it is."""
    is_list = value is None or isinstance(value, (list, tuple))
    if not is_list or any(not isinstance(i, str) for i in value or ()):
        return f"profile_overrides must be a list of 'NAME=VALUE' strings, got {value!r}"
    for item in value or ():
        if '=' not in item:
            return (f'profile_overrides: {item!r} is not NAME=VALUE; NAME is one of '
                    f'{", ".join(parameter_names())}')
    try:
        parse_overrides(value or ())
    except ValueError as error:
        return f'profile_overrides: {error}'
    return None


def check_parameter(name: str, value: Any, structure: ChipStructure | None,
                    profile: NoiseProfile | None) -> str | None:
    """Return why ``value`` is not allowed for parameter ``name``, or None.

    ``structure`` and ``profile`` are None while the parameters that make
    them are declared; what depends on them is not checked then.
    """
    if name == 'laser_power_w':
        return None if profile is None else _check_laser_power(value, profile)
    if name == 'expected_sections':
        return None if structure is None else check_expected_sections(value, structure)
    if name == 'profile_overrides':
        return check_profile_overrides(value)
    if name in STRUCTURAL_PARAMETERS:
        choices = STRUCTURAL_PARAMETERS[name][4]
        if choices and value not in choices:
            return f'{name}: {value!r} is not allowed; allowed are {", ".join(choices)}'
    bounds = _numeric_range(name)
    if bounds is not None:
        low, high = bounds
        if not isinstance(value, (int, float)) or isinstance(value, bool) \
                or not math.isfinite(value) or not low <= value <= high:
            return (f'{name}: {value!r} is not allowed; it must be a number from {low} to '
                    f'{high}')
    return None


def _numeric_range(name: str) -> tuple[Any, Any] | None:
    if name in STRUCTURAL_PARAMETERS:
        int_range, float_range = STRUCTURAL_PARAMETERS[name][2:4]
    elif name in RUNTIME_PARAMETERS:
        int_range, float_range = RUNTIME_PARAMETERS[name][3:5]
    else:
        return None
    return int_range or float_range


def _check_laser_power(value: Any, profile: NoiseProfile) -> str | None:
    limit = profile.max_laser_power_w
    if not isinstance(value, float) or not (value == 0.0 or 0.0 < value <= limit):
        return (f'laser_power_w: {value!r} is not allowed; it must be 0 (the '
                f'profile optical_power_w, {profile.optical_power_w} W) or in '
                f'(0, {limit}] W')
    return None
