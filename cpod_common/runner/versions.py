"""What this installation runs: cpod's own version and the versions of the parts a run depends on.

``cpod --version`` prints them, and the run manifest (:mod:`cpod_common.runner.run_manifest`) carries them so that
services of different installations refuse to run one trial together.
"""

from __future__ import annotations

import platform
from importlib import metadata

PACKAGE = "cpod"
UNKNOWN = "unknown"  # a source tree used without an install: no package metadata
PARTS = ("eclipse-zenoh", "rerun-sdk", "numpy", "numba")  # the distributions whose versions a run reports


def distribution_version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return UNKNOWN


def cpod_version() -> str:
    return distribution_version(PACKAGE)


def version_line() -> str:
    """``cpod 0.1.0 (eclipse-zenoh 1.10.2, rerun-sdk 0.41.0, ..., Python 3.11.2)``."""
    parts = ", ".join(f"{p} {distribution_version(p)}" for p in PARTS)
    return f"{PACKAGE} {cpod_version()} ({parts}, Python {platform.python_version()})"
