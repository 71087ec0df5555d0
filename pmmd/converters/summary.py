"""The closing lines a converter command prints after its run: totals, rejects, its self-check, the manifest."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

from pmmd.shards.schema import LEDGER


def print_summary(manifest: dict[str, Any], out_dir: str | os.PathLike, label: str, selfcheck_line: str | None,
                  what: str = "persons") -> int:
    """The closing lines of a converter CLI: totals, rejects, the self-check, a stand-in warning, the manifest;
    returns the run's exit status: 1 (and a line on stderr) when every image was rejected, so that a conversion
    that wrote nothing never exits 0."""
    import json

    t = manifest["totals"]
    print(f"{label}: {t['images_written']} of {t['images_seen']} images, {t['persons_written']} of "
          f"{t['persons_seen']} {what} written; rejects {json.dumps(t['rejects_by_reason'])}")
    if selfcheck_line:
        print(f"self-check: {selfcheck_line}")
    if (manifest.get("body_model") or {}).get("standin"):
        print("NOTE: made with pmmd's stand-in body model (NOT SMPL): for trying pmmd out, not for training.")
    print(f"manifest: {Path(out_dir) / 'manifest.json'}")
    if t["images_written"] == 0:
        print(f"{label}: nothing written: every image was rejected (reasons in {Path(out_dir) / LEDGER})",
              file=sys.stderr)
        return 1
    return 0
