"""s2r: sim-to-real policy learning on CPU."""
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("s2r")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+source"
