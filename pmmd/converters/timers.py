"""Wall time per conversion stage in this process: :class:`Timer` blocks add to :data:`TIMES`, which the
benchmarks read ('png_decode', 'resize', 'body_model', 'render', 'video_decode', ...)."""

from __future__ import annotations

import time
from collections import defaultdict
from typing import Any

TIMES: dict[str, float] = defaultdict(float)  # seconds per stage in this process (benchmarks read it)


class Timer:
    """``with Timer('render'):`` adds the block's wall time to ``TIMES['render']``."""

    def __init__(self, stage: str) -> None:
        self.stage = stage

    def __enter__(self) -> "Timer":
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc: Any) -> None:
        TIMES[self.stage] += time.perf_counter() - self.t0
