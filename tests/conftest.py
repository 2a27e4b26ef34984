"""
Fixtures of the top-level tests (workspace, lint, and later end-to-end).

The ROS isolation of the run (own ``ROS_DOMAIN_ID``, localhost discovery,
shm cleanup) is applied by the repository-root ``conftest.py``, which pytest
imports first so that the package test folders get it too; this file checks
that it has been applied before any test here imports rclpy.
"""

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
WORKSPACE_SRC = REPO_ROOT / 'ros2_ws' / 'src'

_domain_id = os.environ.get('ROS_DOMAIN_ID', '')
if not _domain_id.isdigit() or not 1 <= int(_domain_id) <= 101:
    raise pytest.UsageError(
        f'ROS_DOMAIN_ID={_domain_id!r}: the repository-root conftest.py did not run; '
        'run pytest from inside the repository')
if not os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE', '').endswith('fastdds_localhost.xml'):
    raise pytest.UsageError('the localhost Fast DDS profile is not set')


@pytest.fixture(scope='session')
def repo_root() -> Path:
    """Return the repository root."""
    return REPO_ROOT


@pytest.fixture(scope='session')
def workspace_src() -> Path:
    """Return ``ros2_ws/src``."""
    return WORKSPACE_SRC
