"""pmmd's cache folder: ``$PMMD_CACHE`` or ``~/.cache/pmmd`` (stand-in body files, numba's compiled kernels)."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    return Path(os.environ.get("PMMD_CACHE", Path.home() / ".cache" / "pmmd"))


def use_numba_cache() -> None:
    """Keep numba's compiled kernels (``@njit(cache=True)``) in ``cache_dir() / "numba"`` unless the user named a
    folder (``NUMBA_CACHE_DIR``). numba reads the folder (``numba.core.config.CACHE_DIR``) when it decorates a
    function, so a kernel module calls this after importing numba and before its decorations."""
    from numba.core import config

    if not config.CACHE_DIR:
        config.CACHE_DIR = str(cache_dir() / "numba")
