"""``python -m pmmd.shards merge OUT_DIR``: write the manifest once every part of a split run has finished (the
merge-only step, e.g. the dependent job of docs/slurm/prepare_merge.sbatch). Exit 1 with one line if it cannot."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from pmmd.cli import OneLineParser, interruptible
from pmmd.shards.manifest import merge


@interruptible("python -m pmmd.shards", "run the merge again: it ends with the same files")
def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="python -m pmmd.shards")
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("merge", help="check all units are present; write manifest.json and rejects.jsonl")
    m.add_argument("out_dir")
    m.add_argument("--no-progress", action="store_true", help="no progress bar (e.g. in batch job logs)")
    args = ap.parse_args(argv)
    if not Path(args.out_dir).is_dir():  # nothing to merge: the command line is wrong (exit 2, pmmd.cli's rule)
        print(f"merge failed: {args.out_dir} is not a folder", file=sys.stderr)
        return 2
    try:
        manifest = merge(args.out_dir, progress=not args.no_progress)
    except (ValueError, OSError) as e:  # incomplete, corrupted, unreadable or unwritable: one line
        print(f"merge failed: {str(e).splitlines()[0] if str(e) else repr(e)}", file=sys.stderr)
        return 1
    print(json.dumps(manifest["totals"], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
