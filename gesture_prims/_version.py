"""The package's version: one source, the installed metadata (pyproject.toml's
``version``), read once at import."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("gesture-prims")
except PackageNotFoundError:  # a source tree put on sys.path, never installed
    __version__ = "0+unknown"
