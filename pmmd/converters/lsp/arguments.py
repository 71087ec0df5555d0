"""``pmmd-prepare lsp`` options (and, with HR-LSPET's layout, ``pmmd-prepare lspet``'s): the command line of
:mod:`pmmd.converters.lsp.command`."""

from __future__ import annotations

import argparse

from pmmd.converters.arguments import add_output_arguments
from pmmd.converters.lsp import reader

HELP = "Leeds Sports Pose (images + joints.mat, 1000 / 1000 split, + EFT fits) -> shards"


def add_arguments(p: argparse.ArgumentParser, layout: reader.Layout = reader.LSP) -> None:
    name = layout.name
    p.add_argument("--root", help=f"{name.upper()} folder holding joints.mat and the images")
    p.add_argument("--split", choices=[k for k, _, _ in layout.splits],
                   help="split: " + ", ".join(f"{k} = images {a + 1}..{b if b else 'last'}"
                                              for k, a, b in layout.splits))
    p.add_argument("--eft", nargs="+", default=[], metavar="EFT_JSON", help="EFT fits (e.g. LSPet_train_ver10.json)")
    p.add_argument("--smpl-dir", help="folder of the neutral SMPL model (default $PMMD_SMPL_DIR)")
    p.add_argument("--out", required=True, help="output folder for shards, manifest.json and rejects.jsonl")
    p.add_argument("--max-reproj-box", type=float, default=0.08,
                   help="reject a fit whose mean joint residual exceeds this share of the box's long side")
    p.add_argument("--images-per-unit", type=int, default=1000)
    add_output_arguments(p, name.upper())
