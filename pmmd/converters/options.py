"""The checks of converter option values that no run can use, each a one-line ValueError (``pmmd-prepare`` exits
2); the options themselves are declared in :mod:`pmmd.converters.arguments`."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any


def check_options(args: Any, counts: tuple[str, ...]) -> None:
    """ValueError (one line) for option values no run can use: each of ``counts`` (argparse dests, e.g.
    'images_per_unit') and ``workers`` / ``max_long_side`` must be >= 1, and ``--out`` must not name a file."""
    for name in ("workers", "max_long_side", *counts):
        value = getattr(args, name, None)
        if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
            raise ValueError(f"--{name.replace('_', '-')} must be a whole number >= 1, got {value!r}")
    out = Path(str(getattr(args, "out", "") or "."))
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder (give a folder for shards and manifest)")


def require_root_and_split(args: Any) -> None:
    """ValueError (one line; pmmd-prepare exits 2) unless ``--root`` and ``--split`` are given or ``--sample`` set
    them."""
    if not getattr(args, "root", None) or not getattr(args, "split", None):
        raise ValueError("--root and --split are required (or --sample)")


def require_smpl_dir(args: Any, fits_option: str | None) -> None:
    """ValueError (one line; pmmd-prepare exits 2) when ``fits_option`` (the option that gives SMPL fits, e.g.
    '--eft'; None: no fits, so no body model is loaded) is given and neither ``--smpl-dir`` nor $PMMD_SMPL_DIR names
    the SMPL folder."""
    from pmmd.body.files import ENV_VAR

    if fits_option and not getattr(args, "smpl_dir", None) and not os.environ.get(ENV_VAR):
        raise ValueError(f"{fits_option} needs --smpl-dir: the SMPL folder with the neutral model the fits are posed "
                         f"with (or set {ENV_VAR})")
