"""shadecmp's version, from one source: the installed distribution's metadata (pyproject.toml)."""

from importlib.metadata import PackageNotFoundError, version

__all__ = ["VERSION"]

try:
    VERSION = version("shadecmp")
except PackageNotFoundError:     # a source tree that was never installed
    VERSION = "0+unknown"
