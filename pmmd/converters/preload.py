"""Imported once by the forkserver that conversion pools fork their workers from (``pmmd.shards.runner.PRELOAD``):
the modules every converter worker needs, and the z-buffer and 3:2 resize kernels loaded from numba's cache
(compiled into it if absent), so that a forked worker starts with all of it instead of paying it per worker and per
run.

Nothing here runs torch: a forkserver must stay free of OpenMP threads, which forked children would inherit
without their threads (pmmd.threads sets each worker's counts after the fork).
"""

from __future__ import annotations

import cv2  # noqa: F401
import h5py  # noqa: F401
import numpy as np
import smplx  # noqa: F401
import torch  # noqa: F401

import pmmd.body.model  # noqa: F401  (trimesh-free since the stand-in generator imports it lazily)
import pmmd.converters.images  # noqa: F401
import pmmd.converters.records  # noqa: F401  (posing, rejected and timers with it)
import pmmd.converters.resize
import pmmd.shards.runner  # noqa: F401
from pmmd.render import render_bodies
from pmmd.shards.mapcodec import encode_maps
from pmmd.shards.schema import encode_depth


def _warm_kernel() -> None:
    """One tiny render: loads (or compiles) the kernel for the argument types conversions call it with."""
    verts = np.array([[0.0, 0.0, 2.0], [0.1, 0.0, 2.0], [0.0, 0.1, 2.0], [0.0, 0.0, 2.1]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int64)
    K = np.array([[20.0, 0.0, 4.0], [0.0, 20.0, 4.0], [0.0, 0.0, 1.0]])
    render_bodies(verts[None], faces, K, (8, 8), alone=True, cull_backfaces=True)
    encode_maps(encode_depth(np.zeros((8, 8), np.float32)), np.zeros((8, 8), np.uint8))  # the writer's kernels


_warm_kernel()
pmmd.converters.resize.warm()
