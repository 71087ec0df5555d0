"""Evaluation: metrics (mm), the AGORA and CRMH-style matchers, protocols, breakdowns, baselines, reports and the
AGORA submission writer (docs/evaluation.md).

Names are imported on first use (PEP 562): the metrics, matchers and protocols are numpy only, and pmmd-eval's
argument checks import no torch."""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "Matching": "matching", "joint_box_iou": "matching", "match_agora": "matching", "match_nearest": "matching",
    "prf1": "matching", "gpe": "metrics", "gpve": "metrics", "mpjpe": "metrics", "pa_mpjpe": "metrics",
    "pa_pve": "metrics", "procrustes_align": "metrics", "pve": "metrics", "root_align": "metrics",
    "PROTOCOLS": "protocols", "Protocol": "protocols", "get_protocol": "protocols",
    "validation_metrics": "validation",
}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'pmmd.evaluate' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"pmmd.evaluate.{_WHERE[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
