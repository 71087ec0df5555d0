"""The ``rle-planar`` codec of a depth + instance map pair (shard schema 5; docs/shard-format.md, "Maps").

Both maps of one image become one byte stream: the instance map as per-row runs, the depth (uint16 mm) only
where it is non-zero, as residuals of a planar predictor that uses only neighbours of the same instance; the
writer stores the stream zstd-compressed in per-image chunks. Lossless for any uint16 / uint8 pair (measured
sizes and decode times: benchmarks/bench_maps.py). Kernels: :mod:`.mapcodec_kernel` (numba, imported lazily).
"""

from __future__ import annotations

import numpy as np

from pmmd.shards.schema import DEPTH_SCALE

_EMPTY_M = np.zeros((0, 0), np.float32)
ERRORS = {-1: "shorter than its header", -2: "bad magic", -3: "section lengths disagree with its size",
          -4: "segments overrun", -5: "a run overruns its row", -6: "residuals overrun", -7: "escapes overrun",
          -8: "a depth pixel without a predictor is not escaped", -9: "a depth value out of range",
          -10: "bytes left over"}


def _kernel():
    from pmmd.shards import mapcodec_kernel  # imports numba; compiles (or loads the cache) on first use

    return mapcodec_kernel


def encode_maps(depth_mm: np.ndarray, instance: np.ndarray) -> np.ndarray:
    """(H, W) uint16 depth (millimetres, 0 = background) and uint8 instance map -> uint8 stream."""
    d = np.ascontiguousarray(depth_mm, np.uint16)
    i = np.ascontiguousarray(instance, np.uint8)
    if d.ndim != 2 or d.shape != i.shape:
        raise ValueError(f"depth {d.shape} and instance {i.shape} must be equal 2-D shapes")
    return _kernel().encode(d, i)


def decode_maps(stream: np.ndarray, h: int, w: int, *, metres: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Stream -> (depth, instance) of shape (h, w): depth float32 metres (``metres``) or uint16 millimetres,
    instance uint8. ValueError for a malformed stream."""
    s = np.ascontiguousarray(stream, np.uint8).reshape(-1)
    mm = np.zeros((h, w), np.uint16)
    inst = np.zeros((h, w), np.uint8)
    out = np.zeros((h, w), np.float32) if metres else _EMPTY_M
    code = _kernel().decode(s, mm, inst, out, np.float32(DEPTH_SCALE))
    if code:
        raise ValueError(f"map stream is malformed ({ERRORS.get(code, code)})")
    return (out if metres else mm), inst
