"""pyflakes over the packages, scripts and tests: no unused imports, undefined names, etc."""
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_pyflakes_is_clean():
    files = sorted(str(p) for pattern in ('vsj_*/vsj_*/*.py', 'vsj_*/setup.py', 'scripts/*.py',
                                          'tests/*.py') for p in ROOT.glob(pattern))
    res = subprocess.run([sys.executable, '-m', 'pyflakes', *files], capture_output=True,
                         text=True)
    assert res.returncode == 0, res.stdout + res.stderr
