"""``--part auto``: which part ``i/N`` of a conversion this Slurm array task converts.

Slurm sets, in every task of ``sbatch --array=...`` (sbatch(1), "OUTPUT ENVIRONMENT VARIABLES"):
``SLURM_ARRAY_TASK_ID`` (this task's index), ``SLURM_ARRAY_TASK_COUNT`` (tasks in the array),
``SLURM_ARRAY_TASK_MIN`` / ``SLURM_ARRAY_TASK_MAX`` (lowest / highest index) and ``SLURM_ARRAY_TASK_STEP`` (the
index step). An array of one range ``A-B[:S]`` (a ``%K`` throttle changes none of them) numbers its COUNT tasks
``MIN, MIN+S, ..., MAX``; task ``ID`` is part ``(ID - MIN) / S`` of ``COUNT``. Any other array (a list such as
``--array=1,4,9``) cannot be numbered 0..COUNT-1 from these variables and is refused, as is a task whose variables
disagree: a wrong mapping would leave units unconverted or convert them twice.
"""

from __future__ import annotations

import os
from typing import Mapping

VARIABLES = ("SLURM_ARRAY_TASK_ID", "SLURM_ARRAY_TASK_COUNT", "SLURM_ARRAY_TASK_MIN", "SLURM_ARRAY_TASK_MAX",
             "SLURM_ARRAY_TASK_STEP")
REQUIRED = VARIABLES[:3]


def _int(env: Mapping[str, str], name: str) -> int | None:
    text = env.get(name, "").strip()
    if not text:
        return None
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"--part auto: {name}={env[name]!r} is not an integer") from None


def slurm_array_part(env: Mapping[str, str] | None = None) -> tuple[int, int]:
    """``(i, N)`` of the running Slurm array task (``env`` defaults to ``os.environ``); ValueError (one line)
    outside an array task or for an array that is not one range."""
    env = os.environ if env is None else env
    missing = [k for k in REQUIRED if not env.get(k, "").strip()]
    if missing:
        raise ValueError(f"--part auto: {', '.join(missing)} not set (not a Slurm array task); submit with "
                         f"sbatch --array=0-<N-1> (docs/slurm/prepare_array.sbatch) or pass --part i/N")
    task, count, lo = (_int(env, k) for k in REQUIRED)
    hi, step = _int(env, "SLURM_ARRAY_TASK_MAX"), _int(env, "SLURM_ARRAY_TASK_STEP")
    seen = " ".join(f"{k.removeprefix('SLURM_ARRAY_TASK_')}={env[k]}" for k in VARIABLES if env.get(k, "").strip())
    if count < 1 or lo < 0:
        raise ValueError(f"--part auto: impossible Slurm array variables ({seen})")
    exact = step is None
    if step is None:  # older Slurm without SLURM_ARRAY_TASK_STEP: the step of a range follows from MIN, MAX, COUNT
        step = 1 if hi is None or count == 1 else max(1, (hi - lo) // (count - 1))
    last = lo + (count - 1) * step  # the range's last index (MAX may name the range's end, e.g. 15 for 0-15:4)
    hi = last if hi is None else hi
    if step < 1 or not (hi == last if exact else last <= hi < last + step):
        raise ValueError(f"--part auto: the array's {count} tasks are not the range {lo}-{hi}:{step} ({seen}; an "
                         f"index list such as --array=1,4,9?); use one range --array=A-B[:S] (a %K throttle is "
                         f"fine) or pass --part i/N")
    if not lo <= task <= last or (task - lo) % step:
        raise ValueError(f"--part auto: task {task} is not one of the array's indices {lo}-{last}:{step} ({seen})")
    return (task - lo) // step, count
