"""The 3DPW converter run in-process on a 3DPW-format release folder (the tests' ``convert``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pmmd.converters.pw3d.arguments import add_arguments
from pmmd.converters.pw3d import command as pw3d
from pmmd.shards import read_manifest


def convert(root: Path, out: Path, *argv: str) -> dict:
    ap = argparse.ArgumentParser()
    add_arguments(ap)
    args = ap.parse_args(["--root", str(root), "--out", str(out), "--no-progress", *argv])
    if "--smpl-dir" not in argv:
        from pmmd.body import standin_dir

        args.smpl_dir = str(standin_dir())
    assert pw3d.run(args) == 0
    return read_manifest(out)
