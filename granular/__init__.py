"""granular: Contact Dynamics of sheared 2D frictionless rigid disks.

Reproduces Lois, Lemaitre & Carlson, "Long range correlations in granular shear flow II",
Phys. Rev. E 76, 021303 (2007). The reference for definitions is ``SPEC.md`` (shared).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("granular")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
