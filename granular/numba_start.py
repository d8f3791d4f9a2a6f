"""Import numba without the SciPy import its BLAS probe costs (start-up, issue 10.3).

The first compiled call in a process makes numba load its numpy support
(``numba.np.arraymath``), which probes for BLAS at import by importing
``scipy.linalg.cython_blas``, i.e. all of ``scipy.linalg``: about 0.15-0.2 s of CPU, a fifth
of a tiny ``granular simulate`` and of a dilute cell's ``granular reduce``. The probe's only
use is the choice of the inner product inside ``np.correlate``/``np.convolve`` when a kernel
that calls them is compiled; granular's kernels call neither, nor any BLAS routine (numba's
``np.dot``/``np.linalg`` check for BLAS again themselves, when compiled). So
:func:`import_numba` imports ``numba.np.arraymath`` with ``scipy.linalg`` marked absent, then
removes the mark: later imports of ``scipy.linalg`` work as usual. Compiled code, and so every
output, is unchanged (the kernels come from numba's cache, or compile to the same code).
"""

from __future__ import annotations

import os
import sys

#: set (to anything) to import numba plainly, should a numba release make the probe's
#: absence matter
OPT_OUT = "GRANULAR_PLAIN_NUMBA_IMPORT"


def import_numba():
    """``numba``, with its numpy support loaded without importing ``scipy.linalg``.

    Nothing is marked when ``scipy.linalg`` is already imported (no gain), when
    ``numba.np.arraymath`` is, or when the environment holds :data:`OPT_OUT`; if the marked
    import fails (another numba version that needs BLAS at import), it is retried unmarked.
    """
    import numba

    if OPT_OUT in os.environ:
        import numba.np.arraymath  # noqa: F401

        return numba
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return numba
    sys.modules["scipy.linalg"] = None  # an import of it raises ImportError meanwhile
    try:
        import numba.np.arraymath  # noqa: F401
    except ImportError:
        pass
    finally:
        if sys.modules.get("scipy.linalg", 0) is None:
            del sys.modules["scipy.linalg"]
    import numba.np.arraymath  # noqa: F401, F811  (a no-op unless the marked import failed)

    return numba
