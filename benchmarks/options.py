"""Options the core benchmarks share: profile, ``--set`` overrides, seed ranges, report name."""

from __future__ import annotations

import argparse

from photonic_mesh.profiles import apply_overrides, get_profile, NoiseProfile


def seed_range(text: str) -> list[int]:
    """``A-B`` (inclusive) or ``N`` (seeds 0..N-1) as a list of seeds."""
    first, dash, last = text.partition('-')
    try:
        seeds = list(range(int(first), int(last) + 1)) if dash else list(range(int(first)))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'seeds must be A-B (a range, inclusive) or N (0..N-1), got {text!r}') from None
    if not seeds or seeds[0] < 0:
        raise argparse.ArgumentTypeError(f'no seeds in {text!r}: use A-B with 0 <= A <= B')
    return seeds


def add_name_option(parser: argparse.ArgumentParser, default: str) -> None:
    """``--name REPORT``: the report's name, reports/REPORT.md and .json."""
    parser.add_argument('--name', default=default,
                        help=f'report name: reports/NAME.md and .json (default {default})')


def add_profile_options(parser: argparse.ArgumentParser, default_profile: str) -> None:
    """``--profile NAME`` and repeatable ``--set NAME=VALUE``."""
    parser.add_argument('--profile', default=default_profile,
                        help=f'noise profile (default {default_profile})')
    parser.add_argument('--set', dest='overrides', action='append', default=[],
                        metavar='NAME=VALUE',
                        help='change one profile parameter (repeatable), e.g. '
                             'heater_time_constant_s=1e-3; "none" turns an optional one off')


def profile_from(parser: argparse.ArgumentParser, args: argparse.Namespace) -> NoiseProfile:
    """Return the profile the options name, or exit with an argparse error saying why not."""
    try:
        return apply_overrides(get_profile(args.profile), args.overrides)
    except ValueError as error:
        parser.error(str(error))
