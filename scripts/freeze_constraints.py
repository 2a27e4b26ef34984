"""
Write requirements/constraints.txt from the packages installed in .venv.

Run with the venv's python after changing requirements/ros.txt or
requirements/python.txt and checking that everything works:

    .venv/bin/python scripts/freeze_constraints.py

Only distributions that pip installed (a ``.dist-info``) are listed: the ROS
wheels also carry ``.egg-info`` folders of their inner packages (``rclpy``,
``std_msgs``, ...) whose names are not PyPI projects.
"""

import importlib.metadata
from pathlib import Path

HEADER = """\
# Full transitive pins of the tested environment, applied as constraints by
# scripts/setup.sh. Regenerate after changing ros.txt or python.txt:
#   .venv/bin/python scripts/freeze_constraints.py
"""


def installed_pins() -> list[str]:
    """Return ``name==version`` of every pip-installed distribution but pip."""
    pins = {}
    for dist in importlib.metadata.distributions():
        path = str(getattr(dist, '_path', ''))
        name = dist.metadata['Name']
        if not path.endswith('.dist-info') or name.lower() == 'pip':
            continue
        pins[name.lower()] = f'{name}=={dist.version}'
    return [pins[key] for key in sorted(pins)]


def main() -> None:
    """Write the constraints file next to the other requirements files."""
    target = Path(__file__).resolve().parent.parent / 'requirements' / 'constraints.txt'
    target.write_text(HEADER + '\n'.join(installed_pins()) + '\n')
    print(f'wrote {target}')


if __name__ == '__main__':
    main()
