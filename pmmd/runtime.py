"""Process settings of third-party libraries that read only an environment variable; a user's value always wins.

Each function sets one variable where it is unset (``os.environ.setdefault``) and is called where the library
needs it, before the library reads it. This is the one module of pmmd that writes the process environment
(tests/body/test_registry.py checks it); pmmd's own settings (``PMMD_*``) are arguments, never written here.
numba's kernel cache has an API and is set through it (:func:`pmmd.cache.use_numba_cache`).
"""

from __future__ import annotations

import os


def omp_passive_wait() -> None:
    """``OMP_WAIT_POLICY=PASSIVE``: torch's and open3d's OpenMP runtimes busy-wait after each parallel region and
    then slow each other down (an SMPL forward right after a render takes several times as long;
    docs/performance.md). Read once, when torch / open3d first load OpenMP: ``import pmmd`` sets it."""
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def pyopengl_egl() -> None:
    """``PYOPENGL_PLATFORM=egl``: PyOpenGL (pyrender's overlays) renders headless over EGL. Read when PyOpenGL is
    first imported: set by the commands that may render and before pyrender's import."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def cublas_deterministic() -> None:
    """``CUBLAS_WORKSPACE_CONFIG=:4096:8``: the cuBLAS workspace that deterministic torch algorithms need on CUDA.
    Read when cuBLAS makes its first handle."""
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")


def quiet_ffmpeg() -> None:
    """``OPENCV_FFMPEG_LOGLEVEL=-8``: OpenCV's FFmpeg back end prints nothing of its own (such as "moov atom not
    found" for every broken video; the reason reaches the reject ledger through an exception instead). Read when
    the back end opens its first file."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
