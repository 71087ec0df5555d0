"""Rendering of SMPL bodies: depth / instance maps and visibility figures (:func:`render_bodies`: an exact
z-buffer, :mod:`.zbuffer`, or open3d ray casting, :mod:`.raycast`; a batched torch z-buffer for the trainer,
:mod:`.torch_zbuffer`), lit mesh overlays for previews (pyrender over EGL, :mod:`.overlay`) and the plotting
primitives of pmmd's pictures (person colours, colour maps, top views: :mod:`.plots`). The renderers'
back ends (open3d, numba, torch, pyrender) are imported lazily, so importing this package loads none of them
and compiles nothing."""

from __future__ import annotations

from .api import DEFAULT_RENDERER, RENDERERS, check_renderer, get_renderer, render_bodies
from .common import RenderResult

__all__ = ["DEFAULT_RENDERER", "RENDERERS", "RayRenderer", "RenderResult", "ZBufferRenderer", "check_renderer",
           "get_renderer", "render_bodies", "render_overlay"]


def __getattr__(name: str):
    if name == "render_overlay":
        from .overlay import render_overlay

        return render_overlay
    if name == "RayRenderer":
        from .raycast import RayRenderer

        return RayRenderer
    if name == "ZBufferRenderer":
        from .zbuffer import ZBufferRenderer

        return ZBufferRenderer
    raise AttributeError(name)
