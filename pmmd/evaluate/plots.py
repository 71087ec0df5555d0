"""Plots of an evaluation: error against distance, and a top view of predicted vs GT pelvis positions."""

from __future__ import annotations

import os
import textwrap
from pathlib import Path
from typing import Sequence

import numpy as np

from pmmd.render import plots
from pmmd.shards.inspect import DISTANCE_EDGES

from .engine import Collected


def _axes(n: int, ncols: int, size=(4.2, 3.6)):
    plt = plots.pyplot()
    rows = max(1, (n + ncols - 1) // ncols)
    fig, ax = plt.subplots(rows, ncols, figsize=(size[0] * ncols, size[1] * rows), squeeze=False)
    return plt, fig, ax.ravel()


def error_vs_distance(runs: Sequence[tuple[str, Collected]], out: str | os.PathLike, matcher: str = "agora") -> Path:
    """Per method: GPE and GPVE (true camera and f=1000*) of every matched pair against its GT pelvis distance,
    with the means of the paper's Table-2 distance bins."""
    plt, fig, ax = _axes(2, 2, (5.5, 4.0))
    edges = np.asarray(DISTANCE_EDGES)
    mids = (edges[:-1] + edges[1:]) / 2
    for k, (label, col) in enumerate(runs):
        a = col.arrays(matcher)
        if not len(a["gpe"]):
            continue
        color = f"C{k}"
        for i, (key, title) in enumerate((("gpe", "GPE"), ("gpve", "GPVE"))):
            for suffix, marker, ls in (("", "o", "-"), ("_f1000", "x", "--")):
                v = a[key + suffix] / 1000.0
                ax[i].scatter(a["distance"], v, s=12, marker=marker, color=color, alpha=0.6,
                              label=f"{label}{' f=1000*' if suffix else ''}")
                idx = np.searchsorted(edges, a["distance"], side="right") - 1
                means = [np.mean(v[idx == b]) if np.any(idx == b) else np.nan for b in range(len(mids))]
                ax[i].plot(mids, means, ls, color=color, lw=1.5)
            ax[i].set_title(f"{title} vs pelvis distance ({matcher} matcher; lines: bin means)", fontsize=8)
    for i in range(2):
        for e in edges:
            ax[i].axvline(e, color="0.8", lw=0.8, zorder=0)
        ax[i].set_xlabel("GT pelvis distance |p| (m)")
        ax[i].set_ylabel("error (m)")
        ax[i].legend(fontsize=6)
    fig.tight_layout()
    path = Path(out) / "error_vs_distance.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def top_view(runs: Sequence[tuple[str, Collected]], out: str | os.PathLike, matcher: str = "agora") -> Path:
    """Per method: camera-frame X-Z (:mod:`pmmd.render.plots`) of GT pelvises (circles) and matched predictions
    (crosses), joined by lines."""
    plt, fig, ax = _axes(len(runs), min(3, max(1, len(runs))))
    for k, (label, col) in enumerate(runs):
        a = col.arrays(matcher)
        axk = ax[k]
        if len(a["gpe"]):
            g, p = a["gt_pelvis"], a["pred_pelvis"]
            plots.link(axk, g, p, "0.6", 0.7)
            plots.mark_gt(axk, g, "C0", 18, "GT pelvis")
            plots.mark_predicted(axk, p, "C3", 18, "predicted pelvis")
        plots.mark_camera(axk, "camera")
        axk.set_title(textwrap.fill(f"{label} (top view, true camera, {matcher} matcher)", 48), fontsize=8)
        axk.set_xlabel("X (m, right)")
        axk.set_ylabel("Z (m, forward)")
        axk.set_aspect("equal", adjustable="datalim")
        axk.legend(fontsize=6)
    for axk in ax[len(runs):]:
        axk.axis("off")
    fig.tight_layout()
    path = Path(out) / "top_view.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
