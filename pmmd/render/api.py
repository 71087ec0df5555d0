"""``render_bodies``: one entry point for both renderers, chosen by name (``renderer: zbuffer | raycast``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..threads import default_threads

if TYPE_CHECKING:
    from .common import RenderResult

RENDERERS = ("zbuffer", "raycast")
DEFAULT_RENDERER = "zbuffer"

_CACHE: dict[tuple, object] = {}


def check_renderer(name: str | None) -> str:
    """``name`` (None: the default) if it is a known renderer; ValueError naming the choices otherwise."""
    name = DEFAULT_RENDERER if name is None else str(name)
    if name not in RENDERERS:
        raise ValueError(f"renderer must be one of {', '.join(RENDERERS)}, got {name!r}")
    return name


def get_renderer(renderer: str | None = None, *, threads: int | None = None, cull_backfaces: bool = False):
    """The per-process renderer object for (renderer, threads, cull_backfaces); ``threads`` only matters for
    ``raycast`` (the z-buffer is single-threaded)."""
    name = check_renderer(renderer)
    key = (name, (int(threads) if threads else default_threads()) if name == "raycast" else 1, bool(cull_backfaces))
    r = _CACHE.get(key)
    if r is None:
        if name == "raycast":
            from .raycast import RayRenderer

            r = RayRenderer(key[1], cull_backfaces=key[2])
        else:
            from .zbuffer import ZBufferRenderer

            r = ZBufferRenderer(cull_backfaces=key[2])
        _CACHE[key] = r
    return r


def render_bodies(vertices, faces, K: np.ndarray, image_size: tuple[int, int], *, alone: bool = True,
                  threads: int | None = None, cull_backfaces: bool = False, renderer: str | None = None
                  ) -> RenderResult:
    """Depth, instance map and per-body visibility of all bodies of one image, in one pass.

    ``vertices``: (P, V, 3) array or list of (V_k, 3) arrays, camera frame (OpenCV, metres); ``faces``: (F, 3)
    shared by all bodies, or a list of P (F_k, 3) arrays; ``K``: intrinsics in the pixel-corner convention;
    ``image_size``: (H, W). ``alone=False`` skips the per-body alone/truncation pass (``alone_pixels`` = -1,
    ``occlusion`` and ``truncation`` NaN). ``renderer``: ``"zbuffer"`` (default) or ``"raycast"`` (open3d, the
    independent reference; ``threads`` are its threads). Renderer objects are reused per process.
    """
    r = get_renderer(renderer, threads=threads, cull_backfaces=cull_backfaces)
    return r.render(vertices, faces, K, image_size, alone=alone)
