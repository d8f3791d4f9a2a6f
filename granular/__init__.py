"""granular: Contact Dynamics of sheared 2D frictionless rigid disks.

Reproduces Lois, Lemaitre & Carlson, "Long range correlations in granular shear flow II",
Phys. Rev. E 76, 021303 (2007). Definitions of every output: ``docs/observables.md``.
"""

import hashlib
import os
from pathlib import Path


def _kernel_hash() -> str:
    """Hash of the package's modules that hold numba kernels (the compiled code's sources),
    and of contracts.py, whose series layout the kernels read as compile-time constants."""
    h = hashlib.sha256()
    for f in sorted(Path(__file__).parent.rglob("*.py")):
        text = f.read_bytes()
        if b"njit(" in text or f.name == "contracts.py":
            h.update(f.name.encode())
            h.update(text)
    return h.hexdigest()[:16]


KERNEL_HASH = _kernel_hash()

# numba's on-disk cache is keyed on each function's own file only: a kernel that inlines a
# function from an edited module would be loaded stale (wrong results or a crash). Keying the
# cache directory on the hash of all kernel modules makes every kernel edit a clean rebuild.
if "NUMBA_CACHE_DIR" not in os.environ:
    _base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    os.environ["NUMBA_CACHE_DIR"] = str(_base / "granular" / "numba" / KERNEL_HASH)

# the one owner of the version: pyproject.toml reads it (tool.setuptools.dynamic), and every
# output records it. A literal, not importlib.metadata, whose import costs ~50 ms per process.
__version__ = "0.1.0"

__all__ = ["__version__", "KERNEL_HASH"]
