"""Start-up of `granular simulate` and `granular reduce` (issue 10.3): neither process imports
pandas or scipy.linalg (0.2-0.4 s and 0.15-0.2 s of CPU each), and numba imported through
granular.numba_start still compiles BLAS calls and leaves scipy.linalg importable."""

import os
import subprocess
import sys

import pytest


def _python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout.split()


def test_import_numba_skips_scipy_linalg_and_leaves_it_importable():
    code = (
        "import sys\n"
        "from granular.numba_start import import_numba\n"
        "nb = import_numba()\n"
        "print('numba.np.arraymath' in sys.modules, 'scipy.linalg' in sys.modules)\n"
        "import numpy as np\n"
        "import scipy.linalg\n"
        "print(scipy.linalg.cython_blas is not None)\n"
        "f = nb.njit(lambda a, b: np.dot(a, b))\n"  # numba's np.dot needs BLAS: found now
        "print(f(np.arange(3.0), np.arange(3.0)))\n"
    )
    assert _python(code) == ["True", "False", "True", "5.0"]


def test_import_numba_with_scipy_linalg_already_imported_changes_nothing():
    code = (
        "import sys, scipy.linalg\n"
        "from granular.numba_start import import_numba\n"
        "import_numba()\n"
        "import numba.np.arraymath as am\n"
        "print(am._HAVE_BLAS, sys.modules['scipy.linalg'] is scipy.linalg)\n"
    )
    assert _python(code) == ["True", "True"]


def test_a_tiny_simulate_imports_neither_pandas_nor_scipy_linalg(tmp_path):
    code = (
        "import sys\n"
        "from granular.cli import main\n"
        f"rc = main(['simulate', '--out', {str(tmp_path / 'run')!r}, '--e', '0.5', '--nu', "
        "'0.5', '--dt', '0.002', '--n-grains', '50', '--strain', '0.02', '--transient', "
        "'0.01', '--progress-every', '0'])\n"
        "print(rc, 'pandas' in sys.modules, 'scipy.linalg' in sys.modules)\n"
    )
    assert _python(code) == ["0", "False", "False"]
    assert (tmp_path / "run" / "contacts.parquet").exists()


def test_the_plain_import_can_be_chosen_by_environment():
    """GRANULAR_PLAIN_NUMBA_IMPORT makes import_numba a plain import (scipy.linalg loaded by
    numba's probe as usual): the way out should a numba release need the probe."""
    code = ("import sys; from granular.numba_start import import_numba; import_numba(); "
            "print('scipy.linalg' in sys.modules)")  # fmt: skip
    env = dict(os.environ, GRANULAR_PLAIN_NUMBA_IMPORT="1")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "True"


_THREADS = (
    "import os\n"
    "from granular.cli import main\n"
    "try:\n"
    "    main(['--version'])\n"
    "except SystemExit:\n"
    "    pass\n"
    "import numpy\n"  # OpenBLAS starts its thread pool here
    "status = open('/proc/self/status').read()\n"
    "print(status.split('Threads:')[1].split()[0], os.environ.get('OPENBLAS_NUM_THREADS'))\n"
)


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs Linux /proc")
def test_the_command_line_starts_numpy_with_one_blas_thread_unless_told_otherwise():
    """granular.cli asks OpenBLAS for one thread before numpy loads (its idle pool costs
    ~0.15 s of CPU per process); a user's OPENBLAS_NUM_THREADS or OMP_NUM_THREADS wins."""
    blas = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
    env = {k: v for k, v in os.environ.items() if k not in blas}

    def run(extra):
        out = subprocess.run(
            [sys.executable, "-c", _THREADS], capture_output=True, text=True, env={**env, **extra}
        )
        return out.stdout.split()[-2:]  # after --version's own line

    assert run({}) == ["1", "1"]  # the process's only thread: no BLAS pool
    assert run({"OPENBLAS_NUM_THREADS": "2"}) == ["2", "2"]
    assert run({"OMP_NUM_THREADS": "2"}) == ["2", "None"]
