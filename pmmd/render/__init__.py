"""Rendering of SMPL bodies: depth / instance maps and visibility figures (CPU ray casting, :mod:`.raycast`),
and lit mesh overlays for previews (pyrender over EGL, :mod:`.overlay`, imported lazily so that importing
this package never creates or loads an OpenGL context)."""

from __future__ import annotations

from .raycast import RayRenderer, RenderResult, render_bodies

__all__ = ["RayRenderer", "RenderResult", "render_bodies", "render_overlay"]


def __getattr__(name: str):
    if name == "render_overlay":
        from .overlay import render_overlay

        return render_overlay
    raise AttributeError(name)
