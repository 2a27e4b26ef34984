"""
Lint gates with the PyPI tools that stand in for ament_lint.

flake8 (99 columns, single quotes: ament_flake8's settings, config in
``.flake8``), pydocstyle (ament_pep257's ignore list, ``.pydocstyle``) and
mypy on the pure core library (``mypy.ini``). Each tool runs in a subprocess
and the test fails with the tool's report when it finds anything. The
``*_detects_violations`` tests make sure the configured tools do check.
"""

from pathlib import Path
import subprocess
import sys

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
# Python code of the project: packages, tests, benchmarks, scripts, root conftest.
LINT_PATHS = ('ros2_ws/src', 'tests', 'benchmarks', 'scripts', 'conftest.py')
CORE_PACKAGE = 'ros2_ws/src/photonic_mesh/photonic_mesh'


def _existing(paths):
    return [path for path in paths if (REPO_ROOT / path).exists()]


def _run(*args: str, cwd: Path = REPO_ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


def _report(result: subprocess.CompletedProcess) -> str:
    return f'exit code {result.returncode}\n{result.stdout}\n{result.stderr}'


def _flake8(*paths: str) -> subprocess.CompletedProcess:
    return _run('flake8', '--config', str(REPO_ROOT / '.flake8'), *paths)


def _pydocstyle(*paths: str) -> subprocess.CompletedProcess:
    return _run('pydocstyle', f'--config={REPO_ROOT / ".pydocstyle"}', *paths)


def _mypy(*paths: str) -> subprocess.CompletedProcess:
    return _run('mypy', '--config-file', str(REPO_ROOT / 'mypy.ini'), '--no-error-summary',
                *paths)


def test_flake8():
    result = _flake8(*_existing(LINT_PATHS))
    assert result.returncode == 0, _report(result)


def test_pydocstyle():
    result = _pydocstyle(*_existing(LINT_PATHS))
    assert result.returncode == 0, _report(result)


def test_mypy_core():
    assert (REPO_ROOT / CORE_PACKAGE / '__init__.py').is_file()
    result = _mypy(CORE_PACKAGE)
    assert result.returncode == 0, _report(result)


DOC = '"' * 3  # a docstring delimiter that does not end this file's strings
BAD_STYLE = '\n'.join([
    f'{DOC}Module with style violations.{DOC}',
    '',
    'x = "double quotes"',
    'y = 1  # this line is long: ' + '.' * 100,
    '',
])
BAD_DOCSTRING = '\n'.join([
    f'{DOC}Module.{DOC}',
    '',
    '',
    'def f():',
    f'    {DOC}no capital letter and no period{DOC}',
    '',
])
BAD_TYPES = '\n'.join([
    f'{DOC}Module.{DOC}',
    '',
    '',
    'def f(n: int) -> str:',
    f'    {DOC}Return the wrong type.{DOC}',
    '    return n',
    '',
])


@pytest.mark.parametrize('tool, source, codes', [
    pytest.param(_flake8, BAD_STYLE, ('Q000', 'E501'), id='flake8'),
    pytest.param(_pydocstyle, BAD_DOCSTRING, ('D400', 'D403'), id='pydocstyle'),
    pytest.param(_mypy, BAD_TYPES, ('return-value',), id='mypy'),
])
def test_lint_detects_violations(tmp_path, tool, source, codes):
    bad = tmp_path / 'test_bad_module.py'
    bad.write_text(source)
    result = tool(str(bad))
    assert result.returncode != 0, _report(result)
    for code in codes:
        assert code in result.stdout, _report(result)
